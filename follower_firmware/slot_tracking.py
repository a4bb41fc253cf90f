"""Slot tracking: a follower's scripted command toward its slot, and the inner loops every
scripted controller shares. numpy only.

It lives with the firmware because a follower of a decentralized residual policy
(``ppo-exp-dec`` / ``ippo`` with ``--residual slot``) computes its own slot command on board,
from its own table of the swarm (:func:`local_slot_actions`), and its actor corrects it. The
leader's slot controller (``leader_brain.runtime.controllers.SlotController``) computes its
followers' rows with the same functions and gains, so the two cannot drift apart.

A follower flies the leader's air velocity plus a proportional correction toward its slot
(capped); the desired velocity's direction becomes a turn rate, its size a speed. The two
inner loops turn those into an action ``(a_v_mps2, alpha_phi_radps2)``: a heading loop
(desired turn rate -> coordinated roll -> roll rate -> roll acceleration, deadbeat on the roll
rate over one decision step) and a speed loop.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from follower_firmware.kinematics import FlightLimits, air_velocity
from follower_firmware.local_observation import SlotTask, slot_points
from follower_firmware.swarm import NUM_UAVS, wrap_angle

SLOT_GAIN_PER_S = 0.35
"""the correction toward the slot per metre of slot error"""
MAX_CORRECTION_MPS = 6.0
"""the correction's cap"""
HEADING_GAIN_PER_S = 0.8
"""a follower's turn rate per radian of heading error"""
ROLL_GAIN_PER_S = 1.5
"""the heading loop's roll rate per radian of roll error"""
SPEED_GAIN_PER_S = 1.0
"""the speed loop's acceleration per m/s of speed error"""
SPEED_MARGIN_MPS = 0.5
"""a follower's desired speed stays this far inside the speed limits"""


class LoopTask(Protocol):
    """What the inner loops read of a task: the leader's ``Mission`` has it, and so has a
    follower's ``LocalTask``."""

    @property
    def limits(self) -> FlightLimits: ...
    @property
    def dt_s(self) -> float: ...


class TrackingTask(SlotTask, LoopTask, Protocol):
    """What :func:`local_slot_actions` reads of a task: the slots and the loops' needs."""


def turn_to_roll_accel(state: np.ndarray, turn_rate_radps: np.ndarray, m: LoopTask,
                       roll_gain: float, phi_limit_rad: float) -> np.ndarray:
    """Roll acceleration that tracks a desired turn rate (positive = counter-clockwise)."""
    lim = m.limits
    psi_rate_to_phi = state[..., 4] / lim.g_mps2
    phi_des = np.clip(np.arctan(-turn_rate_radps * psi_rate_to_phi), -phi_limit_rad,
                      phi_limit_rad)
    w_des = np.clip(roll_gain * (phi_des - state[..., 3]), -lim.w_max_radps, lim.w_max_radps)
    accel: np.ndarray = np.clip((w_des - state[..., 5]) / m.dt_s, -lim.alpha_phi_max_radps2,
                                lim.alpha_phi_max_radps2)
    return accel


def speed_to_accel(state: np.ndarray, speed_mps: np.ndarray, m: LoopTask,
                   gain: float) -> np.ndarray:
    """Acceleration that tracks a desired speed."""
    accel: np.ndarray = np.clip(gain * (speed_mps - state[..., 4]), -m.limits.a_v_max_mps2,
                                m.limits.a_v_max_mps2)
    return accel


def follow_slot(lead_vel_mps: np.ndarray, own: np.ndarray, slot_m: np.ndarray,
                slot_vel_mps: np.ndarray, limits: FlightLimits,
                slot_gain_per_s: float = SLOT_GAIN_PER_S,
                max_correction_mps: float = MAX_CORRECTION_MPS,
                heading_gain_per_s: float = HEADING_GAIN_PER_S) -> tuple[np.ndarray, np.ndarray]:
    """A follower's desired speed and turn rate ``(...)`` each: the leader's air velocity
    ``lead_vel_mps`` ``(..., 2)`` plus the slot's own velocity relative to the leader plus
    the capped correction from its state ``own`` ``(..., 6)`` toward its slot ``slot_m``."""
    corr = slot_gain_per_s * (slot_m - own[..., :2])
    norm = np.linalg.norm(corr, axis=-1, keepdims=True)
    corr *= np.minimum(1.0, max_correction_mps / np.maximum(norm, 1e-9))
    v_des = lead_vel_mps + slot_vel_mps + corr
    speed: np.ndarray = np.clip(np.linalg.norm(v_des, axis=-1),
                                limits.v_min_mps + SPEED_MARGIN_MPS,
                                limits.v_max_mps - SPEED_MARGIN_MPS)
    err_psi = wrap_angle(np.arctan2(v_des[..., 1], v_des[..., 0]) - own[..., 2])
    return speed, heading_gain_per_s * err_psi


def local_slot_actions(known: np.ndarray, ref_heading_rad: np.ndarray, task: TrackingTask,
                       agents: np.ndarray | None = None) -> np.ndarray:
    """The slot commands ``(N, A, 2)`` (physical) of follower ``agents`` (all five by default),
    each from what it knows: its slot placed on the leader as it knows the leader
    (``known[n, i, 0]``, the placement of ``follower_firmware.local_observation``), tracked
    from its own state ``known[n, i, i]``.

    ``known`` and ``ref_heading_rad`` are :func:`~follower_firmware.local_observation.
    local_observations`' ``known`` and ``ref_heading_rad``. The leader's row needs the
    target, its drift and every follower's slot error: the leader's slot controller
    computes it (``leader_brain.runtime.dec_baseline``).
    """
    idx = np.arange(1, NUM_UAVS) if agents is None else np.asarray(agents)
    if idx.size and idx.min() < 1:
        raise ValueError(f"local slot commands are the followers' (agents 1..{NUM_UAVS - 1}); "
                         f"got agents {idx.tolist()}: the leader's row is its slot controller's")
    lead = known[:, idx, 0]
    own = known[:, idx, idx]
    sx, sy = slot_points(lead, ref_heading_rad, idx, task)
    speed, turn = follow_slot(air_velocity(lead), own, np.stack([sx, sy], -1),
                              np.zeros(own.shape[:-1] + (2,)), task.limits)
    out = np.zeros(own.shape[:-1] + (2,))
    out[..., 1] = turn_to_roll_accel(own, turn, task, ROLL_GAIN_PER_S, task.limits.phi_max_rad)
    out[..., 0] = speed_to_accel(own, speed, task, SPEED_GAIN_PER_S)
    return out
