"""The leader's brain: the last delivered state of every UAV, and the decision on it. No I/O.

:class:`LeaderBrain` takes state samples (ODOMETRY from the uplink, decoded), refuses those
that cannot be flights (counted by kind in :attr:`LeaderBrain.rejected`), builds the env's
:class:`~leader_brain.runtime.view.LeaderView` from what it holds (followers predicted to
when the setpoints take effect), asks the decision function, and turns its actions into
one SET_ATTITUDE_TARGET per UAV heard (or in the flight plan).
:mod:`leader_brain.runtime.leader_process` runs it on a link.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import numpy as np

from follower_firmware.link import mavlink
from follower_firmware.messages import setpoint_message
from follower_firmware.params import FirmwareParams
from follower_firmware.swarm import NUM_UAVS
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.view import (
    LeaderView,
    Limits,
    align_to_leader,
    kept_decisions,
    predict,
    track_drift,
)

POSITION_LIMIT_M = 1e5
ENVELOPE_MARGIN = 1.5
"""states beyond the limits times this (or below v_min divided by it) are not flights"""
FUTURE_SLACK_STEPS = 2
"""a follower's state may be stamped at most this many decision steps after the leader's"""
REJECT_KINDS = ("unknown_sysid", "non_finite", "out_of_envelope", "future")
UNHEARD_AGE_S = 1e3
"""age reported for a follower never heard (the observation clips it)"""
Act = Callable[[LeaderView], np.ndarray]
Decision = list[tuple[int, mavlink.MAVLink_message]]
"""(sysid, SET_ATTITUDE_TARGET) per UAV commanded in one decision"""



def firmware_params_of(mission: Mission) -> FirmwareParams:
    """The setpoint mapping's parameters, as the followers' firmware has them."""
    return FirmwareParams.for_swarm(
        limits=mission.limits, d_com_m=mission.d_com_m, dt_s=mission.dt_s,
        v_cruise_mps=mission.cruise_speed_mps, substep_s=mission.dt_s / mission.substeps)


class LeaderBrain:
    """The last delivered state of every UAV and the decision on it. No I/O."""

    def __init__(self, mission: Mission, target: Iterable[float], obstacle: Iterable[float],
                 ref_heading_rad: float, act: Act,
                 planned: np.ndarray | None = None) -> None:
        self.mission = mission
        self.act = act
        self.target = np.asarray(tuple(target), dtype=float)[None, :]
        self.obstacle = np.asarray(tuple(obstacle), dtype=float)[None, :]
        self.ref_heading_rad = float(ref_heading_rad)
        self.states = np.zeros((NUM_UAVS, 6))
        self.stamp_s = np.full(NUM_UAVS, np.nan)
        """sample time of each UAV's last delivered state; NaN = never heard"""
        self.params = firmware_params_of(mission)
        self.decisions = 0
        self.kept = kept_decisions(mission.dt_s)
        self.sent = np.zeros((1, self.kept, NUM_UAVS - 1, 2))
        self.sent_s = np.full((1, self.kept), -np.inf)
        """the followers' setpoints of the last ``kept`` decisions and their times, for the
        prediction: as many as the env's leader remembers (``view.kept_decisions``)"""
        self.limits = Limits.of(mission)
        self.drift = np.zeros((1, 2))
        """the drift estimate from the own track (``view.track_drift``), as the env keeps it"""
        self.rejected = dict.fromkeys(REJECT_KINDS, 0)
        """state samples refused, by kind (see :meth:`on_state`)"""
        self.planned = None if planned is None else np.asarray(planned, dtype=float)
        """each follower's starting state ``(5, 6)`` in the flight plan, or None: what the
        leader knows of a follower before hearing it, as the env's leader at reset"""
        if self.planned is not None and self.planned.shape != (NUM_UAVS - 1, 6):
            raise ValueError(f"planned start states must be 5 rows of 6, got shape "
                             f"{self.planned.shape}")
        self.start_s = np.nan
        """the first decision's time: the flight's start, when the plan's states hold"""

    def _rejects(self, sysid: int, values: list[float], time_s: float) -> str | None:
        """Why a state sample (as floats) must not be used (a ``rejected`` key), or None."""
        m, lim = self.mission, self.mission.limits
        if not 1 <= sysid <= NUM_UAVS:
            return "unknown_sysid"
        if not (all(map(math.isfinite, values)) and math.isfinite(time_s)):
            return "non_finite"
        x, y, _, phi, v, w = values
        if (max(abs(x), abs(y)) > POSITION_LIMIT_M
                or not ENVELOPE_MARGIN ** -1 * lim.v_min_mps <= v <= ENVELOPE_MARGIN * lim.v_max_mps
                or abs(phi) > ENVELOPE_MARGIN * lim.phi_max_rad
                or abs(w) > ENVELOPE_MARGIN * lim.w_max_radps):
            return "out_of_envelope"
        if sysid != 1 and time_s > self.stamp_s[0] + FUTURE_SLACK_STEPS * m.dt_s:
            return "future"  # also when no own state yet: NaN compares false, so it is kept
        return None

    def on_state(self, sysid: int, state: np.ndarray, time_s: float) -> None:
        """A state sample of UAV ``sysid`` arrived (older samples than held are ignored).

        Samples that are not finite, outside the flight envelope, or stamped more than two
        steps after the leader's own latest state are rejected and counted in
        :attr:`rejected`; a follower state held from before the leader's first own state
        that turns out to be stamped in its future is dropped the same way.
        """
        # checked as Python floats: numpy's cost per call on six numbers is most of the time
        values = np.asarray(state, dtype=float).tolist()
        why = self._rejects(sysid, values, time_s)
        if why is not None:
            self.rejected[why] += 1
            return
        i = sysid - 1
        held = float(self.stamp_s[i])
        # A sample that repeats the last one carries no track: so is the SITL vehicle's
        # state while its physics waits out the warm-up, whose clock runs meanwhile.
        if i == 0 and time_s > held and values != self.states[0].tolist():
            self.drift = track_drift(self.drift, self.states[None, 0], state[None],
                                     time_s - held)
        if not time_s < held:  # also when never heard (NaN)
            self.states[i] = state
            self.stamp_s[i] = time_s
        if i == 0:
            future = self.stamp_s[1:] > time_s + FUTURE_SLACK_STEPS * self.mission.dt_s
            if future.any():
                self.rejected["future"] += int(future.sum())
                self.stamp_s[1:][future] = np.nan

    def fresh_since(self, time_s: float) -> bool:
        """Whether every follower heard within two steps has a state newer than ``time_s``."""
        own = self.stamp_s[0]
        if np.isnan(own):
            return False
        recent = self.stamp_s[1:] >= own - 2 * self.mission.dt_s
        return bool(recent.any() and np.all(self.stamp_s[1:][recent] > time_s))

    def view(self) -> LeaderView:
        """The env's LeaderView from what has been delivered; requires the own state.

        Followers are predicted from their samples (or from the first decision, if later) to
        ``command_delay_s`` past now under the setpoints sent since
        (``leader_brain.runtime.view.predict``), then placed relative to the leader at that
        instant (``align_to_leader``), as the env does.
        """
        now_s = self.stamp_s[0]
        if np.isnan(self.start_s):
            self.start_s = now_s
        heard = ~np.isnan(self.stamp_s[1:])
        # A follower not heard yet but in the flight plan is where the plan starts it, as of
        # the flight's start (the env's leader at reset: the starting states, age 0).
        known = self.commanded()
        # A sample from before the flight's start is as old as the flight: until then every
        # UAV holds its initial state (the SITL's warm-up), which the env's leader knows at
        # reset, age 0 (as ``dec_leader.DecLeaderBrain.known``). Counted from its own stamp,
        # a follower whose last warm-up report missed the first decision (its route was
        # still settling) was shown older than one never heard, known from the plan alone.
        stamp = np.where(heard, np.maximum(self.stamp_s[1:], self.start_s), self.start_s)
        age = np.where(known, now_s - stamp, UNHEARD_AGE_S)
        followers = np.where(heard[:, None], self.states[1:], self.states[0])
        if self.planned is not None:
            followers = np.where(known[:, None] & ~heard[:, None], self.planned, followers)
        delay = self.mission.command_delay_s
        # From its stamp, never before the start (the first setpoint): until then the states
        # hold, as the env's from its reset. (Not from the oldest setpoint remembered, which
        # moves on once the ring of setpoints wraps.)
        guess = predict(followers[None], stamp[None],
                        np.array([now_s + delay]), self.sent, self.sent_s, self.limits,
                        delay)[0]
        followers = np.where(known[:, None], guess, followers)
        followers = align_to_leader(followers, self.states[0], delay)
        heading = (self.states[0, 2] if self.mission.slot_frame == "leader"
                   else self.ref_heading_rad)
        return LeaderView(self.states[None, 0].copy(), followers[None], age[None],
                          np.array([heading]), self.target, self.obstacle, self.drift.copy())

    def commanded(self) -> np.ndarray:
        """Whether the leader knows each follower ``(5,)``: heard, or in the flight plan."""
        heard: np.ndarray = ~np.isnan(self.stamp_s[1:])
        return heard | (self.planned is not None)

    def decide(self) -> Decision:
        """(sysid, SET_ATTITUDE_TARGET) for the leader and every follower heard so far (or
        in the flight plan)."""
        if np.isnan(self.stamp_s[0]):
            return []
        view = self.view()
        # A pilot that acts on who has really been heard (the healer) is told: a state from
        # the plan is not a hearing.
        hear = getattr(self.act, "hear", None)
        if hear is not None:
            hear(~np.isnan(self.stamp_s[1:]))
        return self.setpoints(self.act(view), view)

    def setpoints(self, actions: np.ndarray, view: LeaderView) -> Decision:
        """One decision's messages from physical actions ``(1, 6, 2)`` decided on ``view``
        (counted, and their targets kept for the followers' prediction).

        Each carries its targets (``follower_firmware.messages``) from what the leader believes
        of the vehicle when the setpoint takes effect: its own state now, each follower as
        the view predicts it (speed and roll rate do not depend on the alignment).
        """
        actions = np.asarray(actions, dtype=float).reshape(NUM_UAVS, 2)
        believed = np.concatenate([self.states[:1], view.followers[0]], axis=0)
        targets = self.limits.targets(believed, actions)
        slot = self.decisions % self.kept
        self.sent[0, slot], self.sent_s[0, slot] = targets[1:], self.stamp_s[0]
        self.decisions += 1
        time_ms = int(round(self.stamp_s[0] * 1000))
        # as Python floats at once: numpy's per-element access costs more than the messages
        heard = [True, *self.commanded().tolist()]
        w_now, v_end = believed[:, 5].tolist(), targets[:, 0].tolist()
        return [(i + 1, setpoint_message(i + 1, a_v, alpha, w_now[i], self.params, time_ms,
                                         v_end_mps=v_end[i]))
                for i, (a_v, alpha) in enumerate(actions.tolist()) if heard[i]]

