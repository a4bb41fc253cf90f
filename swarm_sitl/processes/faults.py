"""Faults of a SITL run: processes lost mid-run, hang detection, and how the run ended.

The env's :class:`~swarm_sitl.model.outcome.Outcome` judges a *flight*; a SITL run can also end
because a process died or hung, or because the user stopped it. The summary keeps the
judge's verdict in ``flight_outcome`` and puts the run's in ``outcome``: the judge's label
when nothing went wrong, else a :class:`RunEnd` label, with a one-line ``reason``.

A dead process is seen at once by the launcher (it is the parent). A hung one is seen by
whoever waits for it, on simulation time: the radio for the vehicles, the leader's vehicle
for the leader process (:class:`Watchdog`). In lockstep, simulation time stands still
while a process is awaited, so there the wait is bounded in wall seconds instead.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from follower_firmware.swarm import NUM_UAVS
from swarm_sitl.processes.wire import LEADER_PROCESS

HANG_SIM_S = 2.0
"""simulation seconds of silence after which a process counts as hung (four decision
steps; vehicles report every substep, the leader process decides every step)"""
HANG_MIN_WALL_S = 1.0
"""...and at least this many wall seconds, so a loaded machine's scheduling pause at a high
speed-up is not taken for a hang"""


class RunEnd(StrEnum):
    """Run-level outcomes beyond the judge's (the summary's ``outcome`` in those cases)."""

    INTERRUPTED = "interrupted"
    """SIGINT or SIGTERM: the run was stopped, everything written"""
    VEHICLE_LOST = "vehicle_lost"
    """a follower's process died or hung; the others flew on"""
    LEADER_LOST = "leader_lost"
    """the leader process (or its vehicle) died or hung; every vehicle went to failsafe"""
    FAILED = "failed"
    """the radio could not go on (every vehicle lost, traffic never settled)"""
    RADIO_LOST = "radio_lost"
    """the radio process died; the summary was written by the launcher's caller"""


def process_name(subject: int) -> str:
    """``vehicle 4`` (sysid 4) for node 3, ``leader process`` for LEADER_PROCESS."""
    if subject == LEADER_PROCESS:
        return "leader process"
    if 0 <= subject < NUM_UAVS:
        return f"vehicle {subject + 1}"
    raise ValueError(f"no process {subject} in a run")


@dataclass(frozen=True)
class LostProcess:
    """A process of the run that died or hung."""

    subject: int
    """node index 0..5, or LEADER_PROCESS"""
    t_s: float
    """simulation time (the firmware clock, as in the tlogs) when it was noticed"""
    reason: str

    @property
    def name(self) -> str:
        """Its name, as in the launcher's messages."""
        return process_name(self.subject)

    def to_json(self) -> dict[str, str | float | int | None]:
        """For the summary's ``lost`` list."""
        return {"process": self.name, "t_s": round(self.t_s, 3), "reason": self.reason,
                "sysid": self.subject + 1 if self.subject < NUM_UAVS else None}


def leader_gone(lost: dict[int, LostProcess]) -> LostProcess | None:
    """The earliest loss that cuts the swarm off its brain: the leader process or vehicle 1."""
    cut = [p for p in lost.values() if p.subject in (0, LEADER_PROCESS)]
    return min(cut, key=lambda p: p.t_s) if cut else None


def run_end(flight_outcome: str, lost: dict[int, LostProcess], interrupted: str | None,
            failure: str | None, now_s: float) -> tuple[str, str | None]:
    """The run's ``(outcome, reason)``: the judge's label with no reason if all went well."""
    if failure is not None:
        return RunEnd.FAILED.value, f"the radio could not go on at t={now_s:.1f} s: {failure}"
    if interrupted is not None:
        return RunEnd.INTERRUPTED.value, f"interrupted by {interrupted} at t={now_s:.1f} s"
    cut = leader_gone(lost)
    if cut is not None:
        return RunEnd.LEADER_LOST.value, (
            f"{cut.name} lost at t={cut.t_s:.1f} s ({cut.reason}); every vehicle left to its "
            f"failsafe, run ended at t={now_s:.1f} s, flight {flight_outcome}")
    if lost:
        names = ", ".join(f"{p.name} at t={p.t_s:.1f} s ({p.reason})"
                          for p in sorted(lost.values(), key=lambda p: p.t_s))
        return RunEnd.VEHICLE_LOST.value, f"lost {names}; the others flew on: {flight_outcome}"
    return flight_outcome, None


class Watchdog:
    """Silence of one peer, on simulation time with a wall-time floor (module doc).

    It watches only once the peer has been heard: on a loaded machine a process may take a
    while to get going after the start, and that is not a hang (a death is the launcher's
    to see).
    """

    def __init__(self) -> None:
        self.sim_s: float | None = None
        self.wall_s = 0.0

    def feed(self, sim_s: float, wall_s: float) -> None:
        """The peer was heard now."""
        self.sim_s = sim_s
        self.wall_s = wall_s

    def quiet_s(self, sim_s: float) -> float:
        """Simulation seconds since the peer was last heard (0 before it ever was)."""
        return 0.0 if self.sim_s is None else sim_s - self.sim_s

    def silent_s(self, sim_s: float, wall_s: float) -> float | None:
        """Simulation seconds of silence if that counts as hung now, else None."""
        if self.sim_s is None:
            return None
        quiet = sim_s - self.sim_s
        if quiet >= HANG_SIM_S and wall_s - self.wall_s >= HANG_MIN_WALL_S:
            return quiet
        return None
