"""Healing the formation around a follower the leader no longer hears.

A follower goes unheard for one of two reasons: it is gone (its process died, it crashed),
or it is cut off (it flew through a relay that is gone, and is now out of everyone's
range). The leader cannot ask which, but it can tell them apart by where the follower must
be: a cut-off follower flies its failsafe (wings level at cruise, then a loiter circle,
``follower_firmware.setpoint.fallback_command``) from where it was last heard, and the
leader predicts that flight with the firmware's own laws. A follower predicted within range
of someone still heard would be heard if it were there: it counts as gone, until it is
heard again. One predicted out of everyone's range is an orphan.

:class:`Healer` wraps any pilot (a controller or a policy) and, only while some follower is
unheard for :data:`UNHEARD_S`:

* closes the formation: on each slot baseline, the followers not gone take the innermost
  slots of that baseline in their order, so that no survivor is left holding a slot that
  needs a relay no longer there (a follower that would be in range is called gone only
  after :data:`GONE_S`);
* flies the leader (and so the formation, which holds its slots around it) to bring the
  nearest orphan back into range: toward the point where the leader must be for the orphan
  to sit in its slot, :data:`LEAD_S` ahead on the orphan's predicted track, turning faster
  than the formation would (:data:`FETCH_TURN_RADPS`); the pilot sees that point instead of
  the target, and flies the followers. Once the orphan hears anyone of the tree it reports at once
  (``follower_firmware.node``), the leader's setpoints reach it and it rejoins in GUIDED;
* shows the pilot each unheard follower in its slot, so that a controller does not slow its
  turns for an error it cannot correct.

While every follower is heard, the wrapped pilot flies the view unchanged, so a flight
without losses is exactly the wrapped pilot's (the SITL's parity with the env).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from follower_firmware.kinematics import KinState, substep
from follower_firmware.setpoint import fallback_command
from follower_firmware.slot_tracking import speed_to_accel, turn_to_roll_accel
from follower_firmware.swarm import NUM_UAVS, wrap_angle
from leader_brain.runtime.brain import Act, firmware_params_of
from leader_brain.runtime.controllers import crab_heading
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.view import LeaderView, slot_positions

UNHEARD_S = 1.0
"""a follower silent this long (two decision steps of 0.5 s) is gone or cut off: soon, as
an orphan flies straight (wings level) only until its loiter, ``fs_long_s`` after its last
setpoint"""
GONE_S = 3.0
"""...and one that would be in range is called gone only after this long: a follower whose
reports are merely late (a loaded machine, in realtime) must not have its slot given away"""
RANGE_MARGIN = 0.9
"""an unheard follower predicted within this fraction of d_com of a heard node is gone"""
LEAD_S = 4.0
"""how far ahead on the orphan's predicted track the leader aims"""
FETCH_TURN_RADPS = 0.15
"""the leader's turn rate limit while fetching an orphan (the slot controller's own is
0.06, for a formation flying in its slots)"""
FETCH_HEADING_GAIN = 0.8
FETCH_SPEED_GAIN = 0.3
"""leader speed above cruise per metre the meeting point is ahead"""
ORPHAN_GIVE_UP_S = 20.0
"""after this long unheard an orphan is given up, and the pilot flies the target again"""
_FOLLOWERS = NUM_UAVS - 1


@dataclasses.dataclass
class _Unheard:
    """What the leader believes of one follower since it was last heard."""

    since_s: float
    """the leader's clock when it was last heard"""
    state: np.ndarray
    """its state then, flown forward to :attr:`at_s` by the failsafe laws"""
    at_s: float


class Healer:
    """A pilot that closes the formation and fetches orphans (module doc)."""

    def __init__(self, make: Callable[[Mission], Act], mission: Mission) -> None:
        self.make = make
        self.mission = mission
        self.params = firmware_params_of(mission)
        self.inner = make(mission)
        self._closed: dict[tuple[float, ...], Act] = {mission.slot_length_m: self.inner}
        self.t_s = 0.0
        """the leader's clock: decision steps since the start"""
        self.last: list[tuple[float, np.ndarray] | None] = [None] * _FOLLOWERS
        """each follower's latest fresh state and when"""
        self.unheard: dict[int, _Unheard] = {}
        self.gone: set[int] = set()
        self.missing: set[int] = set()
        """unheard, would be in range, not yet for GONE_S"""
        self.orphans: set[int] = set()
        self.rejoined = 0
        """orphans heard again"""
        self.heard: np.ndarray | None = None
        """which followers the leader has heard at all (:meth:`hear`); None: all it shows"""

    @property
    def policy(self) -> object:
        """The wrapped pilot's policy, if it flies one (``swarm fly`` reads its meta)."""
        return getattr(self.inner, "policy", None)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the wrapped pilots' plans (and what was believed of unheard followers)."""
        for act in self._closed.values():
            reset = getattr(act, "reset", None)
            if reset is not None:
                reset(mask)
        self.unheard.clear()
        self.gone.clear()

    def hear(self, heard: np.ndarray) -> None:
        """Which followers ``(5,)`` the leader has heard before the next decision: one it
        shows only from its flight plan was never heard, so it is never missed or fetched."""
        self.heard = np.asarray(heard, dtype=bool)

    def __call__(self, view: LeaderView) -> np.ndarray:
        """Physical actions ``(1, 6, 2)``: the wrapped pilot's, on a healed view."""
        self.t_s += self.mission.dt_s
        if view.own.shape[0] != 1:
            return self.inner(view)  # a batch of env episodes: the env ends on a split
        age = view.age_s[0]
        for i in range(_FOLLOWERS):
            if self.heard is not None and not self.heard[i]:
                continue
            if age[i] <= self.mission.dt_s + 1e-9:
                if i in self.unheard and i in self.orphans:
                    self.rejoined += 1
                self.unheard.pop(i, None)
                self.gone.discard(i)
                self.last[i] = (self.t_s, view.followers[0, i].copy())
            elif age[i] >= UNHEARD_S and i not in self.unheard and self.last[i] is not None:
                since, state = self.last[i]  # type: ignore[misc]
                self.unheard[i] = _Unheard(since, state.copy(), since)
        if not self.unheard:
            self.orphans = set()
            return self.inner(view)
        self._classify(view)
        healed, meet = self._healed_view(view)
        out = self._closed_pilot()(healed)
        if meet is not None:
            out[0, 0] = self._fetch(view, healed.target[0, :2], meet)
        return out

    # ------------------------------------------------------------------ belief
    def _fly(self, u: _Unheard, until_s: float, drift_mps: np.ndarray) -> np.ndarray:
        """``u``'s state flown by the failsafe laws to ``until_s`` (not stored)."""
        p, lim = self.params, self.mission.limits
        h = self.mission.dt_s / self.mission.substeps
        s = KinState(*(np.array(v, dtype=float) for v in u.state))
        t = u.at_s
        while t < until_s - 1e-9:
            a_v, alpha = fallback_command(np.array(t - u.since_s), s.phi_rad, s.speed_mps,
                                          s.w_radps, p)
            s = substep(s, a_v, alpha, h, lim)
            s = s._replace(x_m=s.x_m + drift_mps[0] * h, y_m=s.y_m + drift_mps[1] * h)
            t += h
        return np.array([float(v) for v in s])

    def _classify(self, view: LeaderView) -> None:
        """Advance each unheard follower's belief to now; call it gone or an orphan."""
        drift = view.own_drift_mps[0]
        heard = [view.own[0, :2]] + [view.followers[0, i, :2] for i in range(_FOLLOWERS)
                                     if i not in self.unheard]
        reach = RANGE_MARGIN * self.mission.d_com_m
        self.orphans, self.missing = set(), set()
        for i, u in self.unheard.items():
            if i in self.gone:
                continue  # gone stays gone until heard again: its belief drifts off
            u.state, u.at_s = self._fly(u, self.t_s, drift), self.t_s
            near = min(float(np.hypot(*(u.state[:2] - xy))) for xy in heard)
            silent_s = self.t_s - u.since_s
            if (near < reach and silent_s >= GONE_S) or silent_s > ORPHAN_GIVE_UP_S:
                self.gone.add(i)
            elif near < reach:
                self.missing.add(i)
            else:
                self.orphans.add(i)
        if len(self.unheard) < 2:
            # Cut off means through a relay that is silent too. One follower silent alone
            # (stalled, its reports late) is waited for, not fetched: the fetch's fast turns
            # would shake the formation it is about to rejoin.
            self.missing |= self.orphans
            self.orphans = set()

    # ------------------------------------------------------------------ healing
    def _closed_lengths(self, without: set[int] | None = None) -> tuple[float, ...]:
        """Slot lengths with the slots of ``without`` (default: the gone) closed up on each
        baseline."""
        gone = self.gone if without is None else without
        bearing = np.round(np.degrees(self.mission.slot_bearing_rad), 3)
        length = list(self.mission.slot_length_m)
        out = list(length)
        for b in set(bearing.tolist()):
            line = [i for i in range(_FOLLOWERS) if bearing[i] == b]
            keep = sorted((i for i in line if i not in gone), key=lambda i: length[i])
            for i, slot in zip(keep, sorted(length[i] for i in line), strict=False):
                out[i] = slot
        return tuple(out)

    def _closed_pilot(self) -> Act:
        lengths = self._closed_lengths()
        if lengths not in self._closed:
            self._closed[lengths] = self.make(dataclasses.replace(self.mission,
                                                                  slot_length_m=lengths))
        return self._closed[lengths]

    def _fetch(self, view: LeaderView, aim_m: np.ndarray, meet_m: np.ndarray) -> np.ndarray:
        """The leader's action ``(2,)`` toward ``aim_m``, turning faster than in formation,
        at a speed that closes on the meeting point ``meet_m`` (both ``(2,)``)."""
        m = self.mission
        own = view.own
        heading = crab_heading(own[:, :2], aim_m[None], view.own_drift_mps, own[:, 4])
        turn = np.clip(FETCH_HEADING_GAIN * wrap_angle(heading - own[:, 2]),
                       -FETCH_TURN_RADPS, FETCH_TURN_RADPS)
        ahead = float(np.dot(meet_m - own[0, :2], [np.cos(own[0, 2]), np.sin(own[0, 2])]))
        lim = m.limits
        speed = np.clip(np.array([m.cruise_speed_mps + FETCH_SPEED_GAIN * ahead]),
                        lim.v_min_mps + 0.5, lim.v_max_mps - 0.5)
        alpha = turn_to_roll_accel(own, turn, m, 1.5, lim.phi_max_rad)
        return np.array([speed_to_accel(own, speed, m, 1.0)[0], alpha[0]])

    def _healed_view(self, view: LeaderView) -> tuple[LeaderView, np.ndarray | None]:
        """Unheard followers shown in their slots; the target swapped for the meeting point
        with the nearest orphan, if there is one, :data:`LEAD_S` ahead on its track (and
        that point now, for the leader's speed)."""
        lengths = np.asarray(self._closed_lengths())
        bearing = np.asarray(self.mission.slot_bearing_rad)
        slots = slot_positions(view, bearing, lengths)[0]
        followers = view.followers.copy()
        for i in self.unheard:
            followers[0, i, :2] = slots[i]
            followers[0, i, 2:] = view.own[0, 2:]
        target, meet = view.target, None
        if self.orphans:
            # an orphan is fetched to the slot it will hold once a missing relay is gone
            slots = slot_positions(view, bearing, np.asarray(
                self._closed_lengths(self.gone | self.missing)))[0]
            own = view.own[0, :2]
            i = min(self.orphans,
                    key=lambda j: float(np.hypot(*(self.unheard[j].state[:2] - own))))
            u = self.unheard[i]
            ahead = self._fly(u, self.t_s + LEAD_S, view.own_drift_mps[0])
            offset = slots[i] - own
            target = view.target.copy()
            target[0, :2] = ahead[:2] - offset
            meet = u.state[:2] - offset
        return view._replace(followers=followers, target=target), meet
