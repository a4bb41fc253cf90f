"""Evaluating and saving the decentralized rows (``ppo-exp-dec``, ``ippo``).

:func:`evaluate_dec` runs six actors over the same episodes ``swarm eval`` runs for a seed
(one :class:`~leader_brain.learning.multiagent.MultiAgentBatch` core, reset with that seed,
every episode followed to its own end), so its per-episode outcomes pair with a centralized
pilot's on the same seed. Its statistics carry the keys of
:func:`leader_brain.learning.evaluate.evaluate` that the paper's table needs. numpy only, like
``swarm eval``; writing and checking dec policy files with torch is
``leader_brain.learning.dec_policy_file``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from leader_brain.learning.multiagent import MultiAgentBatch
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.outcome import Outcome

DecActFn = Callable[[np.ndarray], np.ndarray]
"""observations ``(N, 6, LOCAL_OBS_DIM)`` -> normalized actions ``(N, 6, 2)``"""


def evaluate_dec(act: DecActFn, scenario: Scenario, episodes: int, seed: int,
                 residual: str = "", residual_scale: float = 0.3,
                 residual_leader: bool = True) -> dict[str, Any]:
    """``episodes`` episodes from ``seed``; stats plus ``outcome`` and ``returns`` per episode.
    With ``residual`` the actions correct each UAV's slot command (``MultiAgentBatch``; a
    policy file's settings are ``DecPolicy.residual_settings()``)."""
    batch = MultiAgentBatch(scenario, episodes, autoreset=False, residual=residual,
                            residual_scale=residual_scale, residual_leader=residual_leader)
    obs, _ = batch.reset(seed=seed)
    n = episodes
    done = np.zeros(n, dtype=bool)
    outcome = np.zeros(n, dtype=np.int64)
    ret, form, tx = np.zeros(n), np.zeros(n), np.zeros(n)
    unreached = np.zeros(n)
    length = np.zeros(n, dtype=np.int64)
    decide_s = 0.0
    for _ in range(scenario.max_steps):
        t0 = time.perf_counter()
        # a residual's decision includes its slot commands, as a centralized one its controller
        action = batch.physical(act(obs))
        decide_s += time.perf_counter() - t0
        res = batch.step_physical(action)
        live = ~done
        ret += np.where(live, res.reward, 0.0)
        form += np.where(live, res.info["formation_error_m"], 0.0)
        tx += np.where(live, res.info["transmissions"], 0)
        unreached += np.where(live, (~batch.core.downlink[:, 1:]).sum(axis=1), 0)
        length += live
        ended = (res.terminated | res.truncated) & live
        outcome[ended] = res.info["outcome"][ended]
        done |= ended
        obs = res.obs
        if done.all():
            break
    return summarize(scenario, outcome, ret, form, tx, unreached, length,
                     decide_s / max(int(length.max()), 1) / n)


def summarize(scenario: Scenario, outcome: np.ndarray, ret: np.ndarray, form: np.ndarray,
              tx: np.ndarray, unreached: np.ndarray, length: np.ndarray,
              decide_s_per_env_step: float) -> dict[str, Any]:
    """The table's statistics of finished episodes (both eval paths share it)."""
    def rate(k: int) -> float:
        return float(np.mean(outcome == k))
    return {
        "episodes": int(outcome.size), "success_rate": rate(Outcome.SUCCESS),
        "collision_rate": rate(Outcome.COLLISION),
        "comm_failure_rate": rate(Outcome.COMM_FAILURE),
        "timeout_rate": rate(Outcome.TIMEOUT), "return_mean": float(ret.mean()),
        "return_std": float(ret.std()), "reward_mode": scenario.reward.mode,
        "formation_error_mean_m": float((form / np.maximum(length, 1)).mean()),
        "transmissions_per_step": float(tx.sum() / max(length.sum(), 1)),
        "unreached_share": float(unreached.sum() / max(5 * length.sum(), 1)),
        "decision_time_us_mean": 1e6 * decide_s_per_env_step,
        "comm_variant": scenario.comm.variant,
        "outcome": outcome.tolist(), "returns": ret.tolist(),
    }
