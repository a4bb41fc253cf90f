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
from swarm_sitl.config import Scenario
from swarm_sitl.outcome import OUTCOME_NAMES, Outcome

ActFn = Callable[[LeaderView, FormationCore], np.ndarray]
"""view, core -> physical actions ``(N, 6, 2)``"""


class EvalResult(NamedTuple):
    """Per-episode outcomes plus optional tracks ``(steps + 1, N, 6, 2)``."""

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
    """Run ``episodes`` episodes and summarize them (keys documented in the README).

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
    tracks = [core.state[..., :2].copy()] if record_tracks else None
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
        length += live
        ended = (res.terminated | res.truncated) & live
        outcome[ended] = res.outcome[ended]
        done |= ended
        if tracks is not None:
            tracks.append(np.where(done[:, None, None] & ~ended[:, None, None], tracks[-1],
                                   core.state[..., :2]))
        if done.all():
            break
    rate = lambda k: float(np.mean(outcome == k))  # noqa: E731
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
        **core.backend_stats(),
    }
    return EvalResult(stats, outcome, ret, np.stack(tracks) if tracks is not None else None,
                      length, core.target.copy(), core.obstacle.copy())


def outcome_names(outcome: np.ndarray) -> list[str]:
    """Outcome codes as names."""
    return [OUTCOME_NAMES[int(k)] for k in outcome]
