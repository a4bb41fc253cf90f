"""``swarm bench env``: the native vector env against ``SyncVectorEnv`` in the same run.

Both step the keep task with the same random actions: full dynamics, rewards, graph and
protocol. The peer is gymnasium's ``SyncVectorEnv`` over the single env, the standard way to
batch an env that has no native vector version. In the same run:

* the **dynamics-only ceiling**: ``swarm_sitl.model.dynamics.step`` alone on as many UAVs in
  the scenario's dtype (noise drawn once, outside the loop), what the full env would reach
  if rewards, graph, protocol, radio and observation cost nothing; the full env's share of it;
* with a lossy or slow radio in the scenario, the **ideal radio** at the same env count (the
  same scenario with no loss and no delay), and the radio env's share of it;
* with ``--scaling``, the native env's steps/s and the ceiling's at 1, 4, 16, ... 16384 envs
  (each point's two taking turns step by step), and their ratio.

The full env, the ceiling and the ideal radio take turns step by step (each step timed
alone), so the machine's load falls on all alike: their ratios hold on a busy machine where
the absolute figures do not.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from follower_firmware.swarm import NUM_UAVS
from leader_brain.learning.envs import FormationEnv, FormationVectorEnv
from swarm_sitl.model import dynamics
from swarm_sitl.model.config import Scenario

SCALING_ENVS = tuple(4 ** k for k in range(8))
"""env counts of ``--scaling``: 1 ... 16384"""
SCALING_WORK = 1 << 18
"""env-steps per ``--scaling`` point, within ``SCALING_STEPS`` vector steps"""
SCALING_STEPS = (20, 1000)
"""the fewest and the most vector steps of one ``--scaling`` point"""


Stepper = Callable[[int], object]
"""one timed call: step ``i`` of a benchmarked loop"""


def _env_stepper(env: gym.vector.VectorEnv, steps: int, rng: np.random.Generator) -> Stepper:
    env.reset(seed=0)
    shape = env.action_space.shape
    if shape is None:
        raise ValueError(f"{type(env).__name__} has an action space without a shape")
    actions = rng.uniform(-1, 1, (steps, *shape)).astype(np.float32)
    env.step(actions[0])  # warm-up outside the timed loop
    return lambda i: env.step(actions[i])


def _dynamics_stepper(scenario: Scenario, num_envs: int, steps: int,
                      rng: np.random.Generator) -> Stepper:
    """The kinematic model's step alone on ``num_envs`` x 6 UAVs, noise drawn up front."""
    p = dynamics.ModelParams.from_config(scenario.model)
    dtype = np.dtype(scenario.model.dtype)
    state = np.zeros((num_envs, NUM_UAVS, 6), dtype=dtype)
    state[..., 4] = 15.0
    actions = (rng.uniform(-1, 1, (steps, num_envs, NUM_UAVS, 2)) * p.action_max).astype(dtype)
    eta = rng.normal(0.0, 0.01, (num_envs, NUM_UAVS, dynamics.NOISE_DIM)).astype(dtype)
    box = [dynamics.step(state, actions[0], eta, p)]  # warm-up

    def run(i: int) -> None:
        box[0] = dynamics.step(box[0], actions[i], eta, p)

    return run


def _interleaved(steppers: list[Stepper], steps: int) -> list[float]:
    """Seconds each stepper took over ``steps`` calls, taking turns call by call, so a change
    in the machine's load falls on all alike (their ratios are what the bench reports)."""
    spent = [0.0] * len(steppers)
    for i in range(steps):
        for k, run in enumerate(steppers):
            t0 = time.perf_counter()
            run(i)
            spent[k] += time.perf_counter() - t0
    return spent


def _scaling_point(scenario: Scenario, num_envs: int, steps: int,
                   rng: np.random.Generator) -> dict[str, float]:
    """The native env's and the ceiling's env-steps/s at ``num_envs``, taking turns."""
    env = FormationVectorEnv(num_envs=num_envs, scenario=scenario)
    ours, ceiling = _interleaved([_env_stepper(env, steps, rng),
                                  _dynamics_stepper(scenario, num_envs, steps, rng)], steps)
    return {"env_steps_per_s": num_envs * steps / ours,
            "ceiling_env_steps_per_s": num_envs * steps / ceiling,
            "ceiling_ratio": ceiling / ours}


def ideal_radio(scenario: Scenario) -> Scenario:
    """The scenario with a radio that loses and delays nothing."""
    comm = dataclasses.replace(scenario.comm, loss_prob=0.0, ge_good_loss_prob=0.0,
                               ge_bad_loss_prob=0.0, latency_s=0.0, jitter_s=0.0)
    return dataclasses.replace(scenario, comm=comm)


def run_bench_env(args: argparse.Namespace, scenario: Scenario) -> dict[str, Any]:
    """Measure both envs on ``scenario`` and return the figures."""
    if args.num_envs < 1 or args.steps < 1 or args.peer_steps < 1:
        raise ValueError("--num-envs, --steps and --peer-steps must be >= 1")
    rng = np.random.default_rng(0)
    n = args.num_envs
    steppers = [_env_stepper(FormationVectorEnv(num_envs=n, scenario=scenario), args.steps, rng),
                _dynamics_stepper(scenario, n, args.steps, rng)]
    radio = scenario.comm.radio
    with_radio = radio.lossy or radio.delayed
    if with_radio:
        steppers.append(_env_stepper(FormationVectorEnv(num_envs=n, scenario=ideal_radio(
            scenario)), args.steps, rng))
    spent = _interleaved(steppers, args.steps)
    native_sps, ceiling_sps = (n * args.steps / t for t in spent[:2])
    peer = gym.vector.SyncVectorEnv(
        [lambda: FormationEnv(scenario=scenario) for _ in range(n)])
    (t_peer,) = _interleaved([_env_stepper(peer, args.peer_steps, rng)], args.peer_steps)
    peer_sps = n * args.peer_steps / t_peer
    out: dict[str, Any] = {
        "num_envs": n,
        "task": args.task,
        "dtype": scenario.model.dtype,
        "native_env_steps_per_s": native_sps,
        "sync_env_steps_per_s": peer_sps,
        "ratio": native_sps / peer_sps,
        "native_uav_steps_per_s": native_sps * NUM_UAVS,
        "dynamics_uav_steps_per_s": ceiling_sps * NUM_UAVS,
        "ceiling_ratio": native_sps / ceiling_sps,
    }
    if with_radio:
        ideal_sps = n * args.steps / spent[2]
        out.update(ideal_radio_env_steps_per_s=ideal_sps, radio_ratio=native_sps / ideal_sps)
    if getattr(args, "scaling", False):
        lo, hi = SCALING_STEPS
        out["scaling"] = {str(n): _scaling_point(scenario, n,
                                                 min(max(SCALING_WORK // n, lo), hi), rng)
                          for n in SCALING_ENVS}
    return out


def format_bench_env(r: dict[str, Any]) -> str:
    """Human-readable result."""
    lines = [
        f"env steps/s at {r['num_envs']} envs ({r['task']} task, {r['dtype']}, rewards + graph"
        " + protocol)",
        f"  native FormationVectorEnv : {r['native_env_steps_per_s']:>12,.0f}"
        f"   ({r['native_uav_steps_per_s']:,.0f} UAV-steps/s)",
        f"  gymnasium SyncVectorEnv   : {r['sync_env_steps_per_s']:>12,.0f}",
        f"  ratio native / sync       : {r['ratio']:>12.1f} x",
        f"  dynamics-only ceiling     : {r['dynamics_uav_steps_per_s'] / NUM_UAVS:>12,.0f}"
        f"   ({r['dynamics_uav_steps_per_s']:,.0f} UAV-steps/s)",
        f"  full env / ceiling        : {100 * r['ceiling_ratio']:>12.0f} %",
    ]
    if "radio_ratio" in r:
        lines += [f"  ideal radio, same envs    : {r['ideal_radio_env_steps_per_s']:>12,.0f}",
                  f"  this radio / ideal radio  : {100 * r['radio_ratio']:>12.0f} %"]
    if "scaling" in r:
        lines.append(f"  {'scaling: envs':>14} {'env steps/s':>12} {'UAV-steps/s':>12}"
                     f" {'ceiling':>12} {'ceiling UAV':>12} {'share':>6}")
        for n, p in r["scaling"].items():
            ours, top = p["env_steps_per_s"], p["ceiling_env_steps_per_s"]
            lines.append(f"  {n:>14} {ours:>12,.0f} {ours * NUM_UAVS:>12,.0f} {top:>12,.0f}"
                         f" {top * NUM_UAVS:>12,.0f} {100 * p['ceiling_ratio']:>5.0f}%")
    return "\n".join(lines)
