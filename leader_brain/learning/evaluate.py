"""Evaluation of a controller or policy over many episodes, with the statistics of
``swarm eval`` and optional recorded tracks for plotting.

Episodes run in one batched core; every episode is followed until its own end, so the
statistics do not depend on the batch size. Evaluation seeds are a separate stream from
training seeds: ``swarm eval --seed S`` seeds one generator for the whole batch.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from leader_brain.learning.core import FormationCore
from leader_brain.runtime.view import LeaderView
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.outcome import OUTCOME_NAMES, Outcome

ActFn = Callable[[LeaderView, FormationCore], np.ndarray]
"""view, core -> physical actions ``(N, 6, 2)``"""
DELTA_X_STEPS = 10
"""the paper's delta_x (Eq. 44) looks at the last ten steps of an episode"""


def column_offset_m(pos_m: np.ndarray) -> np.ndarray:
    """Mean over the followers of ``|x_0 - x_i|`` ``(N,)`` (the change task's column error)."""
    offset: np.ndarray = np.abs(pos_m[:, 1:, 0] - pos_m[:, :1, 0]).mean(axis=-1)
    return offset


def obstacle_clearance_m(pos_m: np.ndarray, obstacle: np.ndarray) -> np.ndarray:
    """Smallest distance ``(N,)`` of any UAV to the obstacle's edge (negative inside)."""
    dx, dy = pos_m[..., 0] - obstacle[:, None, 0], pos_m[..., 1] - obstacle[:, None, 1]
    clearance: np.ndarray = (np.sqrt(dx * dx + dy * dy) - obstacle[:, None, 2]).min(axis=-1)
    return clearance


class EvalResult(NamedTuple):
    """Per-episode outcomes plus optional tracks: true states ``(steps + 1, N, 6, 6)``
    (``swarm_sitl.model.dynamics`` layout), frozen at each episode's end."""

    stats: dict[str, Any]
    outcome: np.ndarray
    returns: np.ndarray
    tracks: np.ndarray | None
    lengths: np.ndarray
    target: np.ndarray
    obstacle: np.ndarray


def evaluate(act: ActFn, scenario: Scenario, episodes: int, seed: int,
             record_tracks: bool = False,
             make_core: Callable[[Scenario, int], FormationCore] = FormationCore) -> EvalResult:
    """Run ``episodes`` episodes and summarize them (keys documented in docs/learning.md).

    ``make_core`` builds the batched core: the kinematic one, or another physics over the
    same episodes (``leader_brain.learning.jsbsim_core``).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    core = make_core(scenario, episodes)
    try:
        return _run(act, core, scenario, seed, record_tracks)
    finally:
        core.close()


def _run(act: ActFn, core: FormationCore, scenario: Scenario, seed: int,
         record_tracks: bool) -> EvalResult:
    episodes = core.num_envs
    core.reset(seed=seed)
    n = episodes
    done = np.zeros(n, dtype=bool)
    outcome = np.zeros(n, dtype=np.int64)
    ret = np.zeros(n)
    form = np.zeros(n)
    tx = np.zeros(n)
    length = np.zeros(n, dtype=np.int64)
    tracks = [core.state.copy()] if record_tracks else None
    # The last DELTA_X_STEPS column offsets of each episode, as a ring buffer.
    offsets = np.zeros((n, DELTA_X_STEPS))
    clearance = np.full(n, np.inf)
    decide_s = 0.0
    decisions = 0
    for _ in range(scenario.max_steps):
        t0 = time.perf_counter()
        action = act(core.view(), core)
        decide_s += time.perf_counter() - t0
        decisions += 1
        res = core.step(action)
        live = ~done
        ret += np.where(live, res.reward, 0.0)
        form += np.where(live, res.formation_error_m, 0.0)
        tx += np.where(live, res.transmissions, 0)
        pos = core.state[..., :2]
        offsets[live, length[live] % DELTA_X_STEPS] = column_offset_m(pos[live])
        clearance = np.where(live, np.minimum(clearance, obstacle_clearance_m(pos, core.obstacle)),
                             clearance)
        length += live
        ended = (res.terminated | res.truncated) & live
        outcome[ended] = res.outcome[ended]
        done |= ended
        if tracks is not None:
            tracks.append(np.where(done[:, None, None] & ~ended[:, None, None], tracks[-1],
                                   core.state))
        if done.all():
            break

    def rate(k: int) -> float:
        return float(np.mean(outcome == k))

    kept = np.minimum(length, DELTA_X_STEPS)
    delta_x = offsets.sum(axis=1) / np.maximum(kept, 1)
    has_obstacle = bool(np.any(core.obstacle[:, 2] > 0))
    stats = {
        "episodes": n,
        "success_rate": rate(Outcome.SUCCESS),
        "collision_rate": rate(Outcome.COLLISION),
        "comm_failure_rate": rate(Outcome.COMM_FAILURE),
        "obstacle_hit_rate": rate(Outcome.OBSTACLE),
        "timeout_rate": rate(Outcome.TIMEOUT),
        "return_mean": float(ret.mean()),
        "return_std": float(ret.std()),
        "reward_mode": scenario.reward.mode,
        "formation_error_mean_m": float((form / np.maximum(length, 1)).mean()),
        "transmissions_per_step": float(tx.sum() / max(length.sum(), 1)),
        "episode_time_s_mean": float(length.mean() * scenario.model.dt_s),
        "decision_time_us_mean": 1e6 * decide_s / max(decisions, 1) / n,
        "comm_variant": scenario.comm.variant,
        "delta_x_m": float(delta_x.mean()),
        "delta_x_eq44_m": float((delta_x * kept).mean()),
        "obstacle_clearance_min_m": float(clearance.min()) if has_obstacle else None,
        **core.backend_stats(),
    }
    return EvalResult(stats, outcome, ret, np.stack(tracks) if tracks is not None else None,
                      length, core.target.copy(), core.obstacle.copy())


def outcome_names(outcome: np.ndarray) -> list[str]:
    """Outcome codes as names."""
    return [OUTCOME_NAMES[int(k)] for k in outcome]
