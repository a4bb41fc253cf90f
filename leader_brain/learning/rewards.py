"""Rewards and termination tests (docs/design.md, "Rewards") as pure functions over arrays.

Positions are ``(N, 6, 2)`` with index 0 the leader. The formation error, the termination
tests and the outcome come from the world's rules (``swarm_sitl.model.outcome``). Two modes:

* ``paper``: Eq. 9-16 (and 41-48 for the other tasks) with the corrections in docs/paper.md.
  Its scale lets an early crash pay better than a long flight to the target.
* ``default``: sound. Progress is the decrease of the leader's distance to the target
  (potential-based, so it telescopes), formation cost is capped per step, success adds a
  bonus and a crash costs more than all the reward any episode can collect. The bounds are
  checked when the scenario loads (``Scenario._check_reward_order``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Rewards(NamedTuple):
    """One step of reward, batched ``(N,)``."""

    total: np.ndarray
    exploration: np.ndarray
    """PPO-Exp's exploration reward ``r_exp`` (Eq. 34/43/48 in paper mode)"""


def exploration_terms(pos_m: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``R_e,i = -max(|x_i - x_tar|, |y_i - y_tar|)`` for all six ``(N, 6)``."""
    d = np.abs(pos_m - target[:, None, :2])
    terms: np.ndarray = -np.max(d, axis=-1)
    return terms


def obstacle_exploration_terms(pos_m: np.ndarray, obstacle: np.ndarray) -> np.ndarray:
    """``R_e,i^obs = min(|x_i - x_obs|, |y_i - y_obs|)`` ``(N, 6)`` (Eq. 46)."""
    d = np.abs(pos_m - obstacle[:, None, :2])
    terms: np.ndarray = np.min(d, axis=-1)
    return terms


def column_terms(pos_m: np.ndarray) -> np.ndarray:
    """Change task ``R_f,i = -|x_0 - x_i|`` per follower ``(N, 5)`` (Eq. 41, corrected)."""
    terms: np.ndarray = -np.abs(pos_m[:, :1, 0] - pos_m[:, 1:, 0])
    return terms


def paper_reward(task: str, pos_m: np.ndarray, form_err: np.ndarray, target: np.ndarray,
                 obstacle: np.ndarray, success: np.ndarray, crash: np.ndarray,
                 hit: np.ndarray, bonus: float, penalty: float) -> Rewards:
    """The paper's reward: ``sum(R_f) + sum(R_e) + R_d + R_p`` plus the task's terms.

    ``crash`` is collision or communication failure (``R_p``), ``hit`` an obstacle hit.
    """
    r_e = exploration_terms(pos_m, target).sum(axis=-1)
    r_d = np.where(success, bonus, 0.0)
    r_p = np.where(crash, -penalty, 0.0)
    if task == "change":
        r_f = column_terms(pos_m).sum(axis=-1)
        return Rewards(r_f + r_e + r_d + r_p, r_d + r_e + r_f)
    r_f = -form_err.sum(axis=-1)
    if task == "obstacle":
        r_obs = obstacle_exploration_terms(pos_m, obstacle).sum(axis=-1)
        r_o = np.where(hit, -penalty, 0.0)
        return Rewards(r_f + r_e + r_obs + r_o + r_d + r_p, r_d + r_e + r_f + r_obs)
    return Rewards(r_f + r_e + r_d + r_p, r_d + r_e)


def default_reward(dist_prev_m: np.ndarray, dist_now_m: np.ndarray, form_err: np.ndarray,
                   success: np.ndarray, failed: np.ndarray, progress_per_m: float,
                   formation_weight: float, formation_scale_m: float, success_bonus: float,
                   crash_penalty: float, form_err_prev_m: np.ndarray | None = None,
                   formation_progress_per_m: float = 0.0) -> Rewards:
    """The sound default reward; ``failed`` is collision, disconnection or obstacle hit.

    ``form_err_prev_m`` ``(N,)`` is the previous step's mean formation error: with
    ``formation_progress_per_m`` its decrease is rewarded (potential-based, so it telescopes).
    """
    progress = progress_per_m * (dist_prev_m - dist_now_m)
    if form_err_prev_m is not None and formation_progress_per_m > 0:
        progress = progress + formation_progress_per_m * (form_err_prev_m
                                                          - form_err.mean(axis=-1))
    cost = formation_weight * np.minimum(form_err / formation_scale_m, 1.0).mean(axis=-1)
    bonus = np.where(success, success_bonus, 0.0)
    total = progress - cost + bonus - np.where(failed, crash_penalty, 0.0)
    return Rewards(total, progress + bonus)
