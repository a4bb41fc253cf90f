"""Scripted controllers over the leader's view: ``none``, ``greedy`` and ``slot``.

Each is ``make_controller(name, mission)`` -> a callable ``view -> (N, 6, 2)`` physical
actions ``(a_v_mps2, alpha_phi_radps2)``, run on the leader with only what it knows. They
share two inner loops, a heading loop and a speed loop; those and a follower's slot tracking
are the firmware's (``follower_firmware.slot_tracking``), where a follower of a decentralized
residual policy computes its own slot command with them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from follower_firmware import slot_tracking as st
from follower_firmware.kinematics import air_velocity
from follower_firmware.slot_tracking import follow_slot, speed_to_accel, turn_to_roll_accel
from follower_firmware.swarm import NUM_UAVS, wrap_angle
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.view import LeaderView, slot_positions

CONTROLLERS = ("none", "greedy", "slot")


class Controller(Protocol):
    """A scripted controller: the leader's view to physical actions ``(N, 6, 2)``."""

    def __call__(self, view: LeaderView) -> np.ndarray:
        """Decide for every episode of the view."""

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the selected episodes' state (controllers with a plan keep some)."""


class _Stateless:
    """Controllers that decide from the view alone have nothing to reset."""

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Nothing to forget."""


def _bearing(from_xy: np.ndarray, to_xy: np.ndarray) -> np.ndarray:
    d = to_xy - from_xy
    bearing: np.ndarray = np.arctan2(d[..., 1], d[..., 0])
    return bearing


def crab_heading(from_xy: np.ndarray, to_xy: np.ndarray, drift_mps: np.ndarray,
                 airspeed_mps: np.ndarray) -> np.ndarray:
    """The heading ``(N,)`` whose air velocity plus ``drift_mps`` ``(N, 2)`` points the
    ground track from ``from_xy`` at ``to_xy`` (the wind triangle); the plain bearing where
    the drift across the line is as fast as the airspeed.

    Pointing the nose at the target in a crosswind curves the track downwind until the turn
    rate limit cannot follow it near the target: the leader then passes the target circle by
    a few metres and needs a whole slow turn to come back (a timeout).
    """
    d = to_xy - from_xy
    u = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
    along = np.sum(u * drift_mps, axis=-1)
    across = u[..., 0] * drift_mps[..., 1] - u[..., 1] * drift_mps[..., 0]
    margin = airspeed_mps ** 2 - across ** 2
    ground = along + np.sqrt(np.maximum(margin, 0.0))
    air = ground[..., None] * u - drift_mps
    heading: np.ndarray = np.where(margin > 0.0, np.arctan2(air[..., 1], air[..., 0]),
                                   np.arctan2(u[..., 1], u[..., 0]))
    return heading


class NoneController(_Stateless):
    """No control at all: the formation drifts apart under noise."""

    def __call__(self, view: LeaderView) -> np.ndarray:
        """Zero action for every UAV."""
        return np.zeros((view.own.shape[0], NUM_UAVS, 2))


none_controller = NoneController()


@dataclass(frozen=True)
class GreedyController(_Stateless):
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
        out[..., 1] = turn_to_roll_accel(states, err, m, 2.0, m.limits.phi_max_rad)
        out[..., 0] = speed_to_accel(states, speed, m, 1.0)
        return out


@dataclass(frozen=True)
class SlotController(_Stateless):
    """Classical leader-follower slot tracking, tuned to keep the formation while turning.

    Followers fly the leader's velocity plus a proportional correction toward their slot.
    The leader turns toward the target, but its turn rate is limited, and limited further
    while the wings are out of their slots, so that they can catch up before links stretch.
    It steers its ground track, not its nose, at the target (:func:`crab_heading`), so that
    wind does not carry it past.
    """

    mission: Mission
    slot_gain_per_s: float = st.SLOT_GAIN_PER_S
    max_correction_mps: float = st.MAX_CORRECTION_MPS
    heading_gain_per_s: float = st.HEADING_GAIN_PER_S
    leader_heading_gain_per_s: float = 0.3
    leader_turn_limit_radps: float = 0.06
    leader_slow_error_m: float = 6.0
    roll_gain_per_s: float = st.ROLL_GAIN_PER_S
    speed_gain_per_s: float = st.SPEED_GAIN_PER_S

    def __call__(self, view: LeaderView) -> np.ndarray:
        """Actions for the leader and the five followers: hold the slots, fly at the target."""
        m = self.mission
        slots = slot_positions(view, np.asarray(m.slot_bearing_rad), np.asarray(m.slot_length_m))
        return self.fly(view, slots, np.zeros_like(slots), view.target[:, :2])

    def fly(self, view: LeaderView, slots_m: np.ndarray, slot_vel_mps: np.ndarray,
            aim_m: np.ndarray) -> np.ndarray:
        """Followers track ``slots_m`` ``(N, 5, 2)`` moving at ``slot_vel_mps`` relative to the
        leader; the leader heads for the point ``aim_m`` ``(N, 2)``."""
        m = self.mission
        own, fol = view.own, view.followers
        speed_des, fol_turn = follow_slot(air_velocity(own)[:, None], fol, slots_m,
                                          slot_vel_mps, m.limits, self.slot_gain_per_s,
                                          self.max_correction_mps, self.heading_gain_per_s)

        slot_err = np.linalg.norm(slots_m - fol[..., :2], axis=-1).max(axis=-1)
        limit = self.leader_turn_limit_radps * np.clip(
            1.0 - slot_err / self.leader_slow_error_m, 0.15, 1.0)
        lead_err = wrap_angle(crab_heading(own[:, :2], aim_m, view.own_drift_mps, own[:, 4])
                              - own[:, 2])
        lead_turn = np.clip(self.leader_heading_gain_per_s * lead_err, -limit, limit)

        states = np.concatenate([own[:, None, :], fol], axis=1)
        turn = np.concatenate([lead_turn[:, None], fol_turn], axis=1)
        speed = np.concatenate([np.full((own.shape[0], 1), m.cruise_speed_mps), speed_des], 1)
        out = np.zeros(states.shape[:-1] + (2,))
        out[..., 1] = turn_to_roll_accel(states, turn, m, self.roll_gain_per_s,
                                         m.limits.phi_max_rad)
        out[..., 0] = speed_to_accel(states, speed, m, self.speed_gain_per_s)
        return out


def _frame(heading_rad: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(N, 2, 2)`` from a heading frame (forward, left) to the world."""
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


@dataclass(eq=False)
class ColumnMergeController:
    """The change task's classical baseline: slot tracking along a planned transition.

    At an episode's first decision it records where each follower is relative to the leader,
    in the slot frame; over ``merge_s`` seconds every follower's slot then moves from there to
    its goal slot in the column. Follower ``i``'s along-track part moves as time to the power
    ``along_exponent[i]``, its lateral part as time to the power ``lateral_exponent[i]``, so
    that followers fall back before they close in on the centre line. The two wings nearest
    the leader pass the follower behind the leader on their way back: they close in late, so
    they pass it wide. The outer two fall back furthest and lead the column's stretch: they
    close in early and fall back late, so they never run ahead of the column out of radio
    range. No two paths cross, every planned pair stays more than 10 m apart and the chain
    well inside radio range (checked in the tests). The slots' own velocity is fed forward.
    It counts each episode's decisions; :meth:`reset` starts episodes afresh (a vector env's
    autoreset).
    """

    mission: Mission
    merge_s: float = 40.0
    lateral_exponent: tuple[float, ...] = (3.0, 2.0, 3.0, 2.0, 1.0)
    along_exponent: tuple[float, ...] = (1.0, 1.3, 1.0, 1.3, 1.0)
    _start: np.ndarray | None = None
    """``(N, 5, 2)`` each episode's start offsets in the slot frame"""
    _steps: np.ndarray | None = None
    """``(N,)`` decisions so far; -1 = not started"""

    def __post_init__(self) -> None:
        for name in ("lateral_exponent", "along_exponent"):
            value = getattr(self, name)
            if len(value) != NUM_UAVS - 1 or min(value) < 1.0:
                raise ValueError(f"{name} must be {NUM_UAVS - 1} exponents >= 1 (one per "
                                 f"follower; below 1 a slot would start at infinite speed), "
                                 f"got {value}")

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start the episodes selected by ``mask`` (all by default) afresh."""
        if self._steps is not None:
            self._steps[slice(None) if mask is None else mask] = -1

    def plan(self, view: LeaderView) -> tuple[np.ndarray, np.ndarray]:
        """Slot offsets ``(N, 5, 2)`` in the slot frame now, and their rate of change."""
        m = self.mission
        n = view.own.shape[0]
        if self._steps is None or self._start is None or self._steps.shape[0] != n:
            self._start, self._steps = np.zeros((n, NUM_UAVS - 1, 2)), np.full(n, -1)
        fresh = self._steps < 0
        if fresh.any():
            rel = view.followers[fresh, :, :2] - view.own[fresh, None, :2]
            self._start[fresh] = np.einsum("nji,nkj->nki", _frame(view.ref_heading_rad[fresh]),
                                           rel)
            self._steps[fresh] = 0
        bearing, length = np.asarray(m.slot_bearing_rad), np.asarray(m.slot_length_m)
        goal = np.stack([np.cos(bearing), np.sin(bearing)], -1) * length[:, None]
        dt, total = m.dt_s, max(self.merge_s, m.dt_s)
        s = np.minimum(self._steps * dt / total, 1.0)[:, None, None]
        ds = np.where(s < 1.0, dt / total, 0.0)
        k = np.stack([self.along_exponent, self.lateral_exponent], -1)[None]
        weight = s ** k
        # d(s^k)/ds, with 0^0 = 1 at the start for k = 1
        slope = k * np.where(s > 0, np.maximum(s, 1e-12) ** (k - 1), (k == 1.0) * 1.0)
        rate = slope * ds / dt
        delta = goal[None] - self._start
        return self._start + delta * weight, delta * rate

    def __call__(self, view: LeaderView) -> np.ndarray:
        """Follow each episode's plan one decision step further."""
        offsets, rates = self.plan(view)
        assert self._steps is not None
        self._steps += 1
        rot = _frame(view.ref_heading_rad)
        slots = view.own[:, None, :2] + np.einsum("nij,nkj->nki", rot, offsets)
        return SlotController(self.mission).fly(view, slots,
                                                np.einsum("nij,nkj->nki", rot, rates),
                                                view.target[:, :2])


@dataclass(eq=False)
class ObstacleAvoidController:
    """The obstacle task's classical baseline: the leader flies round the obstacle by two
    waypoints while the followers hold their slots.

    At its first decision, if the straight line from the leader to the target passes closer
    than ``radius + reach_m`` to the obstacle's centre, it plans two waypoints beside the
    obstacle, ``radius + reach_m`` off that line's through-centre normal on the side away from
    the obstacle, one ``reach_m`` before and one ``reach_m`` past it along the line (far
    enough past that the last leg to the target does not cut back in while the target lies
    300 m or more beyond). The leader takes each waypoint in turn, counted as passed when it
    is level with it along the line, then flies to the target. :meth:`reset` plans episodes
    afresh (a vector env's autoreset).
    """

    mission: Mission
    reach_m: float = 50.0
    """the formation's reach from the leader (its longest slot, 40 m) plus a margin"""
    leader_turn_limit_radps: float = 0.12
    """twice the keep task's: the detour needs the turns, and the wings keep up"""
    leader_slow_error_m: float = 15.0
    _waypoints: np.ndarray | None = None
    """``(N, 2, 2)``; NaN where no detour is needed"""
    _axis: np.ndarray | None = None
    _next: np.ndarray | None = None
    """``(N,)`` the next waypoint, 2 = the target, -1 = not planned yet"""

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Plan the episodes selected by ``mask`` (all by default) afresh at their next view."""
        if self._next is not None:
            self._next[slice(None) if mask is None else mask] = -1

    def _plan(self, view: LeaderView) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Waypoints ``(N, 2, 2)``, line direction ``(N, 2)`` and first leg ``(N,)``."""
        lead, tgt, obs = view.own[:, :2], view.target[:, :2], view.obstacle
        r_eff = obs[:, 2] + self.reach_m
        to_tgt = tgt - lead
        u = to_tgt / np.maximum(np.linalg.norm(to_tgt, axis=-1), 1e-9)[:, None]
        n = np.stack([-u[:, 1], u[:, 0]], -1)
        rel = obs[:, :2] - lead
        along = np.einsum("ni,ni->n", rel, u)
        cross = np.einsum("ni,ni->n", rel, n)
        blocked = (obs[:, 2] > 0) & (along > 0) & (np.abs(cross) < r_eff)
        side = np.where(cross >= 0, -1.0, 1.0)[:, None]  # obstacle on the left: pass right
        beside = obs[:, :2] - cross[:, None] * n + side * r_eff[:, None] * n
        wps = np.stack([beside - self.reach_m * u, beside + self.reach_m * u], axis=1)
        return np.where(blocked[:, None, None], wps, np.nan), u, np.where(blocked, 0, 2)

    def aim(self, view: LeaderView) -> np.ndarray:
        """The point ``(N, 2)`` the leader heads for now."""
        n = view.own.shape[0]
        if self._next is None or self._next.shape[0] != n:
            self._waypoints, self._axis = np.zeros((n, 2, 2)), np.zeros((n, 2))
            self._next = np.full(n, -1)
        assert self._waypoints is not None and self._axis is not None
        fresh = self._next < 0
        if fresh.any():
            wps, axis, first = self._plan(view)
            self._waypoints[fresh], self._axis[fresh] = wps[fresh], axis[fresh]
            self._next[fresh] = first[fresh]
        lead = view.own[:, :2]
        for k in range(2):
            wp = self._waypoints[:, k]
            passed = np.einsum("ni,ni->n", lead - wp, self._axis) >= 0
            self._next = np.where((self._next == k) & passed, k + 1, self._next)
        rows = np.arange(lead.shape[0])
        ahead = self._waypoints[rows, np.minimum(self._next, 1)]
        return np.where((self._next < 2)[:, None], ahead, view.target[:, :2])

    def __call__(self, view: LeaderView) -> np.ndarray:
        """Hold the slots; the leader goes round the obstacle."""
        slot = SlotController(self.mission, leader_turn_limit_radps=self.leader_turn_limit_radps,
                              leader_slow_error_m=self.leader_slow_error_m)
        m = self.mission
        slots = slot_positions(view, np.asarray(m.slot_bearing_rad), np.asarray(m.slot_length_m))
        return slot.fly(view, slots, np.zeros_like(slots), self.aim(view))


def make_controller(name: str, mission: Mission) -> Controller:
    """A scripted controller by name; one of :data:`CONTROLLERS`. ``slot`` is the task's
    classical baseline: plain slot tracking on keep, with the column-merge plan on change,
    with tangent-path avoidance on obstacle."""
    if name == "none":
        return none_controller
    if name == "greedy":
        return GreedyController(mission)
    if name == "slot":
        if mission.task == "change":
            return ColumnMergeController(mission)
        if mission.task == "obstacle":
            return ObstacleAvoidController(mission)
        return SlotController(mission)
    raise ValueError(f"unknown controller {name!r}; choose one of {', '.join(CONTROLLERS)}")
