"""A residual policy's action on its baseline: numpy only.

A residual policy's physical action is ``clip(base + residual_scale * policy, +-max)``, where
``base`` is a scripted controller's action and ``policy`` the policy's own physical action
(its normalized action times the limits). The centralized pilot
(``leader_brain.runtime.pilot``) and a decentralized policy's UAVs
(``follower_firmware.dec_actor``) combine them here, so the rule is written once.
"""

from __future__ import annotations

from typing import TypedDict

import numpy as np

from follower_firmware.swarm import NUM_UAVS

DEC_BASELINES = ("slot",)
"""the baselines a decentralized policy may correct: each UAV's own slot command
(``follower_firmware.slot_tracking``, ``leader_brain.runtime.dec_baseline``)"""


class ResidualSettings(TypedDict):
    """A residual policy's settings, as keywords of the envs and evaluations that fly it
    (a training config's and a policy file's: ``PPOConfig``, ``DecPolicy``)."""

    residual: str
    residual_scale: float
    residual_leader: bool


def residual_scales(scale: float, leader: bool) -> np.ndarray:
    """Per-UAV residual scales ``(6, 1)``: ``scale`` each, 0 for the leader unless ``leader``."""
    out = np.full((NUM_UAVS, 1), scale)
    if not leader:
        out[0] = 0.0
    return out


def combine_residual(base: np.ndarray, residual: np.ndarray, scale: float | np.ndarray,
                     action_max: np.ndarray) -> np.ndarray:
    """``clip(base + scale * residual, +-action_max)`` over ``(..., 2)`` physical actions
    (``scale`` a number or per-UAV, :func:`residual_scales`)."""
    out: np.ndarray = np.clip(base + scale * residual, -action_max, action_max)
    return out


def on_baseline(action: np.ndarray, action_max: np.ndarray, base: np.ndarray | None = None,
                scale: float | np.ndarray = 1.0) -> np.ndarray:
    """Normalized actions ``(..., 2)`` (clipped to [-1, 1]) as physical ones: times
    ``action_max``, then on ``base`` (physical, same shape) by :func:`combine_residual` when
    there is one."""
    physical: np.ndarray = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0) * action_max
    if base is None:
        return physical
    return combine_residual(base, physical, scale, action_max)
