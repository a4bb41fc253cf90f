"""``swarm bench env``: the native vector env against ``SyncVectorEnv`` in the same run.

Both step the keep task with the same random actions: full dynamics, rewards, graph and
protocol. The peer is gymnasium's ``SyncVectorEnv`` over the single env, the standard way to
batch an env that has no native vector version.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import gymnasium as gym
import numpy as np

from follower_firmware.swarm import NUM_UAVS
from leader_brain.learning.envs import FormationEnv, FormationVectorEnv
from swarm_sitl.model.config import Scenario


def _time_steps(env: gym.vector.VectorEnv, steps: int, rng: np.random.Generator) -> float:
    env.reset(seed=0)
    actions = rng.uniform(-1, 1, (steps,) + env.action_space.shape).astype(np.float32)
    env.step(actions[0])  # warm-up outside the timed loop
    t0 = time.perf_counter()
    for a in actions:
        env.step(a)
    return time.perf_counter() - t0


def run_bench_env(args: argparse.Namespace, scenario: Scenario) -> dict[str, Any]:
    """Measure both envs on ``scenario`` and return the figures."""
    if args.num_envs < 1 or args.steps < 1 or args.peer_steps < 1:
        raise ValueError("--num-envs, --steps and --peer-steps must be >= 1")
    rng = np.random.default_rng(0)
    native = FormationVectorEnv(num_envs=args.num_envs, scenario=scenario)
    t_native = _time_steps(native, args.steps, rng)
    peer = gym.vector.SyncVectorEnv(
        [lambda: FormationEnv(scenario=scenario) for _ in range(args.num_envs)])
    t_peer = _time_steps(peer, args.peer_steps, rng)
    native_sps = args.num_envs * args.steps / t_native
    peer_sps = args.num_envs * args.peer_steps / t_peer
    return {
        "num_envs": args.num_envs,
        "task": args.task,
        "dtype": scenario.model.dtype,
        "native_env_steps_per_s": native_sps,
        "sync_env_steps_per_s": peer_sps,
        "ratio": native_sps / peer_sps,
        "native_uav_steps_per_s": native_sps * NUM_UAVS,
    }


def format_bench_env(r: dict[str, Any]) -> str:
    """Human-readable result."""
    return (f"env steps/s at {r['num_envs']} envs ({r['task']} task, {r['dtype']}, rewards + graph"
            " + protocol)\n"
            f"  native FormationVectorEnv : {r['native_env_steps_per_s']:>12,.0f}"
            f"   ({r['native_uav_steps_per_s']:,.0f} UAV-steps/s)\n"
            f"  gymnasium SyncVectorEnv   : {r['sync_env_steps_per_s']:>12,.0f}\n"
            f"  ratio native / sync       : {r['ratio']:>12.1f} x")
