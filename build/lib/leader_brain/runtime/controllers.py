"""Scripted controllers over the leader's view: ``none``, ``greedy`` and ``slot``.

Each is ``make_controller(name, mission)`` -> a callable ``view -> (N, 6, 2)`` physical
actions ``(a_v_mps2, alpha_phi_radps2)``, run on the leader with only what it knows. They
share two inner loops: a heading loop (desired turn rate -> coordinated roll -> roll rate ->
roll acceleration, deadbeat on the roll rate over one decision step) and a speed loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from follower_firmware.swarm import NUM_UAVS, wrap_angle
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.view import LeaderView, slot_positions

Controller = Callable[[LeaderView], np.ndarray]
CONTROLLERS = ("none", "greedy", "slot")


def turn_to_roll_accel(state: np.ndarray, turn_rate_radps: np.ndarray, m: Mission,
                       roll_gain: float, phi_limit_rad: float) -> np.ndarray:
    """Roll acceleration that tracks a desired turn rate (positive = counter-clockwise)."""
    psi_rate_to_phi = state[..., 4] / m.g_mps2
    phi_des = np.clip(np.arctan(-turn_rate_radps * psi_rate_to_phi), -phi_limit_rad,
                      phi_limit_rad)
    w_des = np.clip(roll_gain * (phi_des - state[..., 3]), -m.w_max_radps, m.w_max_radps)
    accel: np.ndarray = np.clip((w_des - state[..., 5]) / m.dt_s, -m.alpha_phi_max_radps2,
                                m.alpha_phi_max_radps2)
    return accel


def speed_to_accel(state: np.ndarray, speed_mps: np.ndarray, m: Mission,
                   gain: float) -> np.ndarray:
    """Acceleration that tracks a desired speed."""
    accel: np.ndarray = np.clip(gain * (speed_mps - state[..., 4]), -m.a_v_max_mps2,
                                m.a_v_max_mps2)
    return accel


def _bearing(from_xy: np.ndarray, to_xy: np.ndarray) -> np.ndarray:
    d = to_xy - from_xy
    bearing: np.ndarray = np.arctan2(d[..., 1], d[..., 0])
    return bearing


def none_controller(view: LeaderView) -> np.ndarray:
    """No control at all: the formation drifts apart under noise."""
    return np.zeros((view.own.shape[0], NUM_UAVS, 2))


@dataclass(frozen=True)
class GreedyController:
    """The paper's Greedy row: each UAV turns hard toward its own goal, ignoring the rest."""

    mission: Mission

    def __call__(self, view: LeaderView) -> np.ndarray:
        """Leader to the target, each follower straight at its slot point."""
        m = self.mission
        states = np.concatenate([view.own[:, None, :], view.followers], axis=1)
        slots = slot_positions(view, np.asarray(m.slot_bearing_rad), np.asarray(m.slot_length_m))
        goals = np.concatenate([view.target[:, None, :2], slots], axis=1)
        err = wrap_angle(_bearing(states[..., :2], goals) - states[..., 2])
        dist = np.linalg.norm(goals - states[..., :2], axis=-1)
        speed = np.where(np.arange(NUM_UAVS) == 0, m.cruise_speed_mps,
                         m.cruise_speed_mps + 0.5 * dist * np.cos(err))
        out = np.zeros(states.shape[:-1] + (2,))
        out[..., 1] = turn_to_roll_accel(states, err, m, 2.0, m.phi_max_rad)
        out[..., 0] = speed_to_accel(states, speed, m, 1.0)
        return out


@dataclass(frozen=True)
class SlotController:
    """Classical leader-follower slot tracking, tuned to keep the formation while turning.

    Followers fly the leader's velocity plus a proportional correction toward their slot.
    The leader turns toward the target, but its turn rate is limited, and limited further
    while the wings are out of their slots, so that they can catch up before links stretch.
    """

    mission: Mission
    slot_gain_per_s: float = 0.35
    max_correction_mps: float = 6.0
    heading_gain_per_s: float = 0.8
    leader_heading_gain_per_s: float = 0.3
    leader_turn_limit_radps: float = 0.06
    leader_slow_error_m: float = 6.0
    roll_gain_per_s: float = 1.5
    speed_gain_per_s: float = 1.0

    def __call__(self, view: LeaderView) -> np.ndarray:
        """Actions for the leader and the five followers."""
        m = self.mission
        own, fol = view.own, view.followers
        slots = slot_positions(view, np.asarray(m.slot_bearing_rad), np.asarray(m.slot_length_m))
        lead_vel = own[:, None, 4:5] * np.stack([np.cos(own[:, 2]), np.sin(own[:, 2])], -1)[:, None]
        corr = self.slot_gain_per_s * (slots - fol[..., :2])
        norm = np.linalg.norm(corr, axis=-1, keepdims=True)
        corr *= np.minimum(1.0, self.max_correction_mps / np.maximum(norm, 1e-9))
        v_des = lead_vel + corr
        speed_des = np.clip(np.linalg.norm(v_des, axis=-1), m.v_min_mps + 0.5, m.v_max_mps - 0.5)
        err_psi = wrap_angle(np.arctan2(v_des[..., 1], v_des[..., 0]) - fol[..., 2])
        fol_turn = self.heading_gain_per_s * err_psi

        slot_err = np.linalg.norm(slots - fol[..., :2], axis=-1).max(axis=-1)
        limit = self.leader_turn_limit_radps * np.clip(
            1.0 - slot_err / self.leader_slow_error_m, 0.15, 1.0)
        lead_err = wrap_angle(_bearing(own[:, :2], view.target[:, :2]) - own[:, 2])
        lead_turn = np.clip(self.leader_heading_gain_per_s * lead_err, -limit, limit)

        states = np.concatenate([own[:, None, :], fol], axis=1)
        turn = np.concatenate([lead_turn[:, None], fol_turn], axis=1)
        speed = np.concatenate([np.full((own.shape[0], 1), m.cruise_speed_mps), speed_des], 1)
        out = np.zeros(states.shape[:-1] + (2,))
        out[..., 1] = turn_to_roll_accel(states, turn, m, self.roll_gain_per_s, m.phi_max_rad)
        out[..., 0] = speed_to_accel(states, speed, m, self.speed_gain_per_s)
        return out


def make_controller(name: str, mission: Mission) -> Controller:
    """A scripted controller by name; one of :data:`CONTROLLERS`."""
    if name == "none":
        return none_controller
    if name == "greedy":
        return GreedyController(mission)
    if name == "slot":
        return SlotController(mission)
    raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
