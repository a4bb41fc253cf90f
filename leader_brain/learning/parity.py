"""Do the numpy runtime, onnxruntime and the torch actor give the same actions?

Two sets of observations: random ones (wide, so the normalizer's clip and the action clip are
exercised) and ones recorded from flights of the env core flown by the policy itself on its
own task. Errors are the largest absolute difference of the physical action (m/s^2, rad/s^2)
from the numpy runtime's.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from leader_brain.learning.core import FormationCore
from leader_brain.runtime.observation import OBS_DIM, build_observation
from leader_brain.runtime.pilot import make_policy_pilot
from leader_brain.runtime.policy import NumpyPolicy, load_policy
from swarm_sitl.model.config import load_scenario

TOLERANCE = 1e-5
"""the largest physical action difference between runtimes the export accepts"""


def random_observations(n: int = 2000, seed: int = 0) -> np.ndarray:
    """``(n, OBS_DIM)`` float32 observations, wide enough to saturate both clips."""
    return np.random.default_rng(seed).normal(0.0, 3.0, (n, OBS_DIM)).astype(np.float32)


def recorded_observations(policy: NumpyPolicy, envs: int = 8, steps: int = 100,
                          seed: int = 12345) -> np.ndarray:
    """Observations the leader saw while ``policy`` flew ``envs`` episodes of its task."""
    sc = load_scenario(str(policy.meta["task"]))
    core = FormationCore(sc, envs)
    core.reset(seed=seed)
    pilot = make_policy_pilot(policy, core.mission)
    seen = []
    for _ in range(steps):
        view = core.view()
        seen.append(build_observation(view, core.mission))
        core.step(pilot(view))
    return np.concatenate(seen)


def torch_physical(policy: NumpyPolicy, obs: np.ndarray) -> np.ndarray | None:
    """The torch actor's physical actions ``(N, 6, 2)`` from the same arrays; None without
    torch."""
    try:
        import torch

        from leader_brain.learning.networks import actor_from_arrays
    except ModuleNotFoundError:
        return None
    actor = actor_from_arrays(policy.arrays, policy.arch)
    with torch.no_grad():
        mean = actor.mean(torch.from_numpy(obs))
        if policy.output == "tanh":
            mean = torch.tanh(mean)
        unit = mean.clamp(-1.0, 1.0).numpy().astype(np.float64)
    return unit.reshape(len(obs), -1, 2) * policy.action_scale


def parity(policy: NumpyPolicy, onnx_path: Path | None) -> dict[str, Any]:
    """Max abs action error of onnxruntime and torch against numpy, per observation set."""
    peer = load_policy(onnx_path) if onnx_path is not None else None
    out: dict[str, Any] = {"tolerance": TOLERANCE}
    for name, obs in (("random", random_observations()),
                      ("recorded", recorded_observations(policy))):
        want = policy.act_physical(obs)
        row: dict[str, Any] = {"observations": len(obs)}
        if peer is not None:
            row["onnxruntime"] = float(np.max(np.abs(peer.act_physical(obs) - want)))
        got = torch_physical(policy, obs)
        row["torch"] = None if got is None else float(np.max(np.abs(got - want)))
        out[name] = row
    return out


def worst(result: dict[str, Any]) -> float:
    """The largest error of a :func:`parity` result (0 when no peer ran)."""
    return max((v for k in ("random", "recorded") for n, v in result[k].items()
                if n != "observations" and v is not None), default=0.0)
