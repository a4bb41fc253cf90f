"""Ground truth of a SITL flight: outcome per decision step, statistics, the JSON summary.

The radio process is the only one that sees every true position, so it judges the flight,
with the same rules as the env (``swarm_sitl.model.outcome``), after each decision step.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import NotRequired, TypedDict

import numpy as np

from follower_firmware import protocol
from follower_firmware.link import LinkError, TlogLink, TlogWriter
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.outcome import Outcome, formation_errors, judge_states
from swarm_sitl.model.scenario import EpisodeSetup
from swarm_sitl.processes.wire import Counters

SUMMARY_KEYS = ("reached_target", "outcome", "steps", "sim_time_s", "wall_time_s",
                "realtime_factor", "collisions", "comm_failures", "formation_error_mean_m",
                "transmissions", "packets_dropped", "bad_packets", "failsafe_events")


class MediumStats(TypedDict):
    """The radio medium's counters (``swarm_sitl.processes.medium.Medium.stats``)."""

    transmissions: int
    deliveries: int
    losses: int
    duplicates: int
    packets_dropped: int
    bad_packets: int


class RadioStats(MediumStats):
    """The summary's ``radio`` section: the medium's counters and the radio's settings."""

    bad_datagrams: int
    foreign_datagrams: int
    requests_resent: int
    """lockstep requests asked again because no answer came in time (``radio.RESEND_S``)"""
    latency_s: float
    jitter_s: float
    loss_model: str
    loss_prob: float
    """the long-run loss per link (``swarm_sitl.model.radio_model.mean_loss_prob``)"""


class ContactGap(TypedDict):
    """One spell a follower was out of contact with the leader (no path in range)."""

    sysid: int
    from_t_s: float
    """simulation (firmware) time the spell began"""
    to_t_s: float | None
    """when it was back in contact; None if it never was before the end"""
    duration_s: float


class FlightSummary(TypedDict):
    """The JSON run summary: :data:`SUMMARY_KEYS` first, then details."""

    reached_target: bool
    outcome: str
    steps: int
    sim_time_s: float
    wall_time_s: float
    realtime_factor: float
    collisions: int
    comm_failures: int
    formation_error_mean_m: float
    transmissions: int
    packets_dropped: int
    bad_packets: int
    failsafe_events: int
    transmissions_per_step: float
    radio: RadioStats
    vehicles: dict[str, Counters]
    """each reporting vehicle's counters by node index"""
    out_of_contact: list[ContactGap]
    """every spell a follower was out of contact (:class:`FlightJudge`)"""
    # The radio process adds these, which the judge does not know.
    clock: NotRequired[str]
    speedup: NotRequired[float | None]
    seed: NotRequired[int]
    vehicles_reporting: NotRequired[int]
    flight_outcome: NotRequired[str]
    """the judge's verdict (``outcome`` is the run's: ``swarm_sitl.processes.faults.RunEnd``)"""
    reason: NotRequired[str | None]
    """one line on why the run ended as it did, when it is not the judge's verdict"""
    lost_vehicles: NotRequired[list[int]]
    """system ids of the vehicles whose process was lost"""
    end_t_s: NotRequired[float]
    """simulation (firmware-clock, as in the tlogs) time at which the run ended"""
    lost: NotRequired[list[dict[str, str | float | int | None]]]
    """every process lost, when, and why (``swarm_sitl.processes.faults.LostProcess``)"""


class FlightJudge:
    """Accumulates one flight's truth, decision step by decision step.

    With ``end_on_comm_failure`` (the env's rule) a split range graph ends the flight.
    Without, it is an event: each follower out of contact (not in the leader's component of
    the range graph) is recorded with when and for how long (:attr:`contact`), and the
    flight ends on target (the leader there, no collision or obstacle hit, and every
    follower still in the run in contact), collision, obstacle or time.
    """

    def __init__(self, scenario: Scenario, setup: EpisodeSetup,
                 end_on_comm_failure: bool = True, t0_s: float = 0.0) -> None:
        self.scenario = scenario
        self.end_on_comm_failure = end_on_comm_failure
        self.t0_s = t0_s
        """simulation (firmware) time of flight step 0, for the contact records"""
        self.contact: list[ContactGap] = []
        """every spell a follower was out of contact (the last ones maybe still open)"""
        self._open: dict[int, ContactGap] = {}
        self.target = setup.target[0]
        self.obstacle = setup.obstacle[0]
        self.ref_heading_rad = float(setup.ref_heading_rad[0])
        bearing, length = scenario.formation.goal_slots
        self._bearing = np.radians(np.asarray(bearing))
        self._length = np.asarray(length)
        self.steps = 0
        self.collisions = 0
        self.comm_failures = 0
        self.outcome = Outcome.RUNNING
        self._form_err_sum = 0.0
        self.tracks: list[np.ndarray] = [setup.state[0].copy()]

    def _ref_heading(self, states: np.ndarray) -> float:
        if self.scenario.formation.slot_frame == "leader":
            return float(states[0, 2])
        return self.ref_heading_rad

    def observe(self, states: np.ndarray, alive: np.ndarray | None = None) -> Outcome:
        """Judge the true states ``(6, 6)`` after one more decision step; returns the outcome.

        ``alive`` ``(6,)``: False for a UAV whose process was lost; the rest are judged
        among themselves (``judge_states``), and only they count in the formation error.
        """
        sc = self.scenario
        self.steps += 1
        self.tracks.append(np.array(states, dtype=float))
        verdict = judge_states(states[None], self.target[None], self.obstacle[None],
                               sc.comm.d_com_m, sc.comm.d_cra_m,
                               None if alive is None else alive[None])
        self.collisions += int(verdict.collision[0])
        self.comm_failures += int(verdict.comm_failure[0])
        cut = self._note_contact(states, alive)
        err = formation_errors(states[None, :, :2], np.array([self._ref_heading(states)]),
                               self._bearing, self._length)[0]
        if alive is not None and alive[1:].any():
            err = err[alive[1:]]
        self._form_err_sum += float(err.mean())
        self.outcome = Outcome(int(verdict.outcome[0]))
        if not self.end_on_comm_failure and self.outcome == Outcome.COMM_FAILURE:
            # an event, not the end: judged again without it, and no success while a
            # follower in the run is out of contact
            hit = bool(verdict.obstacle_hit[0])
            at_target = verdict.target_distance_m[0] <= self.target[2]
            self.outcome = (Outcome.OBSTACLE if hit else Outcome.SUCCESS
                            if at_target and not cut else Outcome.RUNNING)
        return self.outcome

    def _note_contact(self, states: np.ndarray, alive: np.ndarray | None) -> bool:
        """Open and close the out-of-contact spells; whether a follower is out now."""
        sc = self.scenario
        pos = states[:, :2]
        up = np.ones(states.shape[0], dtype=bool) if alive is None else alive
        adj = protocol.adjacency(pos, sc.comm.d_com_m) & up[:, None] & up[None, :]
        labels = protocol.component_labels(adj)
        t_s = round(self.t0_s + self.steps * sc.model.dt_s, 3)
        out = False
        for node in range(1, states.shape[0]):
            cut = bool(up[node] and labels[node] != labels[0])
            out |= cut
            gap = self._open.get(node)
            if gap is None and cut:
                gap = {"sysid": node + 1, "from_t_s": t_s, "to_t_s": None, "duration_s": 0.0}
                self._open[node] = gap
                self.contact.append(gap)
            elif gap is not None:
                gap["duration_s"] = round(t_s - gap["from_t_s"], 3)
                if not cut:
                    # back in contact, or out of the run (then the spell stays open)
                    gap["to_t_s"] = t_s if up[node] else None
                    del self._open[node]
        return out

    def time_out(self) -> None:
        """The run ended by its step or duration limit while still flying."""
        if self.outcome == Outcome.RUNNING:
            self.outcome = Outcome.TIMEOUT

    def summary(self, dt_s: float, wall_time_s: float, radio: RadioStats,
                counters: Mapping[int, Counters]) -> FlightSummary:
        """The JSON run summary: the required keys first, then details."""
        sim_time_s = self.steps * dt_s
        return {
            "reached_target": self.outcome == Outcome.SUCCESS,
            "outcome": self.outcome.label,
            "steps": self.steps,
            "sim_time_s": sim_time_s,
            "wall_time_s": wall_time_s,
            "realtime_factor": sim_time_s / wall_time_s if wall_time_s > 0 else 0.0,
            "collisions": self.collisions,
            "comm_failures": self.comm_failures,
            "formation_error_mean_m": self._form_err_sum / self.steps if self.steps else 0.0,
            "transmissions": radio["transmissions"],
            # the radio's (an addressed packet lost or out of range) plus the firmware's
            # (valid frames without a route, looping, for another sysid, unexpected)
            "packets_dropped": radio["packets_dropped"] + sum(
                int(c.get("packets_dropped", 0)) for c in counters.values()),
            # every process's: the firmware's and the vehicle hosts' (in their counters) and
            # the radio's (malformed air envelopes, internal datagrams dropped)
            "bad_packets": radio["bad_packets"] + radio["bad_datagrams"] + sum(
                int(c.get("bad_packets", 0)) for c in counters.values()),
            "failsafe_events": sum(int(c.get("failsafe_events", 0)) for c in counters.values()),
            "transmissions_per_step": radio["transmissions"] / max(1, self.steps),
            "radio": radio,
            "vehicles": {str(k): counters[k] for k in sorted(counters)},
            "out_of_contact": self.contact,
        }


def stub_summary(outcome: str, reason: str) -> dict[str, object]:
    """The summary of a run whose radio (the judge) wrote none: what is known, and why."""
    unknown: dict[str, object] = dict.fromkeys(SUMMARY_KEYS)
    return {**unknown, "reached_target": False, "outcome": outcome, "flight_outcome": None,
            "reason": reason, "lost_vehicles": [], "lost": []}


def write_summary(path: str | Path, summary: FlightSummary) -> None:
    """Write the summary JSON (sorted keys, so equal flights give equal files)."""
    Path(path).write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")


def write_tracks(path: str | Path, tracks: list[np.ndarray]) -> None:
    """Save true states ``(steps + 1, 6, 6)`` per decision step as ``.npy``."""
    np.save(Path(path), np.stack(tracks))


def _tlog_records(path: Path) -> Iterator[tuple[float, bytes]]:
    link = TlogLink(path)
    try:
        while True:
            try:
                yield link.recv_record()
            except EOFError:
                return
            except LinkError:
                return  # a process killed mid-write leaves its last record cut: keep the rest
    finally:
        link.close()


def merge_tlogs(parts: list[Path], out: Path) -> int:
    """Merge per-vehicle ``.tlog`` files into one, ordered by timestamp; returns records."""
    records = [(time_s, index, frame) for index, part in enumerate(parts) if Path(part).exists()
               for time_s, frame in _tlog_records(part)]
    records.sort(key=lambda r: (r[0], r[1]))
    with TlogWriter(out) as writer:
        for time_s, _, frame in records:
            writer.write(frame, time_s)
    return len(records)
