"""The settings one SITL run shares between its processes, written once as JSON.

The launcher writes ``run.json`` into the log directory and starts every simulator process
with ``--config`` pointing at it, so all of them read the same scenario, seed, ports and
clock. Each process derives its initial conditions from the seed itself
(``swarm_sitl.scenario``), exactly as the env does.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

from swarm_sitl.config import NUM_UAVS, Scenario, scenario_from_dict, scenario_to_dict

CLOCKS = ("lockstep", "realtime")
HOST = "127.0.0.1"


class RunConfigError(ValueError):
    """A run setting is out of its allowed range."""


@dataclass(frozen=True)
class RunConfig:
    """Everything the radio and vehicle processes of one run need."""

    scenario: dict
    """the scenario as a plain mapping (``scenario_to_dict``)"""
    seed: int
    clock: str
    speedup: float
    """realtime only: simulation seconds per wall second"""
    duration_s: float
    """simulation time limit; the scenario's max_steps also ends the run"""
    radio_port: int
    vehicle_ports: tuple[int, ...]
    companion_port: int
    """the leader vehicle's companion (leader process) link, udpin on HOST"""
    gcs_url: str
    log_dir: str
    summary_path: str
    latency_s: float = 0.0
    """radio latency per air packet, realtime only (lockstep delivers within the step)"""
    reply_timeout_s: float = 10.0
    """lockstep: wall seconds a process may take to answer before it counts as hung"""
    warmup_ticks: int = 2
    """decision steps of firmware time before the flight, physics held at the initial state,
    so every node has learned its neighbours and routes when the first decision is made (the
    env's leader knows the whole initial formation); the firmware clock runs
    ``warmup_ticks * dt_s`` ahead of the flight clock"""
    transit_log: bool = False
    """realtime: record per-packet send/arrival times for ``swarm bench sitl``"""

    def __post_init__(self) -> None:
        if self.clock not in CLOCKS:
            raise RunConfigError(f"--clock must be one of {CLOCKS}, got {self.clock!r}")
        if not (math.isfinite(self.speedup) and self.speedup > 0):
            raise RunConfigError(f"--speedup must be a positive number, got {self.speedup}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise RunConfigError(f"--duration must be a positive number, got {self.duration_s}")
        if len(self.vehicle_ports) != NUM_UAVS:
            raise RunConfigError(f"need {NUM_UAVS} vehicle ports, got {len(self.vehicle_ports)}")
        if self.warmup_ticks < 0 or self.warmup_ticks * self.dt_s >= 1.5:
            raise RunConfigError("warmup_ticks * dt_s must be in [0, 1.5 s) so the firmware's "
                                 "setpoint failsafe does not trip before the first decision")
        if self.latency_s < 0:
            raise RunConfigError(f"radio latency must be >= 0, got {self.latency_s}")
        if self.latency_s > 0 and self.clock != "realtime":
            raise RunConfigError("radio latency needs --clock realtime (lockstep delivers every "
                                 "packet within its decision step, as the env does)")

    def load_scenario(self) -> Scenario:
        """The run's scenario as a validated dataclass."""
        return scenario_from_dict(self.scenario)

    @property
    def dt_s(self) -> float:
        """The decision step (one lockstep tick)."""
        return float(self.scenario["model"]["dt_s"])

    @property
    def warmup_s(self) -> float:
        """Firmware time at flight time 0."""
        return self.warmup_ticks * self.dt_s

    @property
    def max_ticks(self) -> int:
        """Decision steps the run may last: the scenario's limit or the duration, if shorter."""
        by_duration = int(math.floor(self.duration_s / self.dt_s + 1e-9))
        return max(1, min(int(self.scenario["max_steps"]), by_duration))

    def write(self, path: Path) -> None:
        """Write as JSON."""
        Path(path).write_text(json.dumps(dataclasses.asdict(self), indent=2))

    @classmethod
    def read(cls, path: Path) -> RunConfig:
        """Read a file written by :meth:`write`."""
        data = json.loads(Path(path).read_text())
        data["vehicle_ports"] = tuple(data["vehicle_ports"])
        return cls(**data)

    @classmethod
    def for_scenario(cls, scenario: Scenario, **kwargs: object) -> RunConfig:
        """Build from a Scenario dataclass plus the other fields."""
        return cls(scenario=scenario_to_dict(scenario), **kwargs)  # type: ignore[arg-type]
