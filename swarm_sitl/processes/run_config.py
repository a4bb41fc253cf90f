"""The settings one SITL run shares between its processes, written once as JSON.

The launcher writes ``run.json`` into the log directory and starts every simulator process
with ``--config`` pointing at it, so all of them read the same scenario, seed, ports and
clock, and the same episode: derived once from (scenario, seed) by
``swarm_sitl.model.scenario.sitl_episode``, exactly as the env's first episode for that seed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import secrets
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from follower_firmware.autopilot import AUTOPILOTS
from follower_firmware.keys import write_private
from follower_firmware.swarm import NUM_UAVS
from swarm_sitl.backends import BACKENDS
from swarm_sitl.model.config import Scenario, scenario_from_dict
from swarm_sitl.model.scenario import SitlEpisode, episode_from_dict
from swarm_sitl.processes.wire import TOKEN_BYTES

CLOCKS = ("lockstep", "realtime")
END_ON = ("none", "comm_failure")
"""what else ends a flight besides target, collision, obstacle and time: ``comm_failure`` is
the env's rule (for parity runs); ``none`` leaves a split swarm flying (it may heal)"""
HOST = "127.0.0.1"


class RunConfigError(ValueError):
    """A run setting is out of its allowed range."""


def new_token() -> str:
    """A fresh run token for :attr:`RunConfig.token`."""
    return secrets.token_hex(TOKEN_BYTES)


@dataclass(frozen=True)
class RunConfig:
    """Everything the radio and vehicle processes of one run need."""

    scenario: dict[str, Any]
    """the scenario as a plain mapping (``scenario_to_dict``)"""
    seed: int
    episode: dict[str, Any]
    """the run's episode (``swarm_sitl.model.scenario.episode_to_dict``)"""
    clock: str
    speedup: float
    """realtime only: simulation seconds per wall second"""
    duration_s: float
    """simulation time limit; the scenario's max_steps also ends the run"""
    radio_port: int
    vehicle_ports: tuple[int, ...]
    companion_port: int
    """the leader vehicle's companion (leader process) link, udpin on HOST"""
    leader_port: int
    """the leader process's own port on HOST: the only peer the companion link talks to"""
    gcs_url: str
    log_dir: str
    summary_path: str
    reply_timeout_s: float = 10.0
    """lockstep: wall seconds a process may take to answer before it counts as hung"""
    warmup_ticks: int = 2
    """decision steps of firmware time before the flight, physics held at the initial state,
    so every node has learned its neighbours and routes when the first decision is made (the
    env's leader knows the whole initial formation); the firmware clock runs
    ``warmup_ticks * dt_s`` ahead of the flight clock"""
    transit_log: bool = False
    """realtime: record per-packet send/arrival times for ``swarm bench sitl``"""
    backend: str = "kinematic"
    """each vehicle's physics (``swarm_sitl.backends.BACKENDS``)"""
    key_file: str | None = None
    """the swarm's signing key file (``follower_firmware.keys``); None flies unsigned"""
    autopilot: str = "native"
    """``native``: the firmware drives the backend; ``arduplane`` / ``px4``: the backend sits
    behind that autopilot personality in its own process (``swarm_sitl.processes.airframe``)"""
    autopilot_tc_scale: float = 1.0
    """the personalities' attitude loops this many times slower than their defaults (what the
    adapters assume): a mismatch to fly the swarm through"""
    launcher_port: int = 0
    """the launcher's own port on HOST, from which it reports dead processes to the radio"""
    token: str = ""
    """the run's secret (hex, ``swarm_sitl.processes.wire.TOKEN_BYTES``) that every internal
    datagram carries; :meth:`write` keeps the file private"""
    router_port: int = 0
    """the ground-station router's port on HOST, which every vehicle sends its ground-station
    frames to (``swarm_sitl.processes.gcs_router``); 0: no router, each vehicle sends to
    :attr:`gcs_url` from its own socket"""
    gcs_ports: tuple[int, ...] = ()
    """with a router: each vehicle's own ground-station port on HOST (the router talks to
    these only)"""
    gcs_tcp_base: int = 0
    """with a router: vehicle sysid N's TCP endpoint is this + 10 (N - 1); 0: none"""
    gcs_udp_base: int = 0
    """with a router: vehicle sysid N's UDP endpoint is this + N; 0: none"""
    start_epoch_s: float = dataclasses.field(default_factory=time.time)
    """Unix time the run was configured: every ``.tlog`` record is stamped this plus its
    simulation time, so log tools show the flight's real date"""

    end_on: str = "none"
    """:data:`END_ON`"""
    kill_at: tuple[tuple[int, float], ...] = ()
    """fault drill: (sysid, flight time s) of each vehicle that SIGKILLs itself then"""
    dec_policy: str | None = None
    """a decentralized policy's folder: every follower's vehicle runs its own actor of it
    (``swarm_sitl.processes.dec_host``); None: the followers fly the leader's setpoints"""
    companions: bool = False
    """with an autopilot in realtime: every UAV's firmware is a ``swarm follower`` process on
    its airframe's pty (``swarm_sitl.processes.air_node``), the deployable companion"""
    modem_ports: tuple[int, ...] = ()
    """companion runs: each follower's radio modem on HOST, the one peer of its ``--radio``,
    served by the radio medium (``swarm_sitl.processes.air_radio``)"""
    companion_radio_ports: tuple[int, ...] = ()
    """companion runs: each ``swarm follower``'s own radio port on HOST (``--radio``)"""

    def __post_init__(self) -> None:
        if self.end_on not in END_ON:
            raise RunConfigError(f"--end-on must be one of {END_ON}, got {self.end_on!r}")
        for sysid, t_s in self.kill_at:
            if not (1 <= sysid <= NUM_UAVS and math.isfinite(t_s) and t_s >= 0):
                raise RunConfigError(f"--kill {sysid}@{t_s}: needs a sysid 1..{NUM_UAVS} and "
                                     "a flight time >= 0 s")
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
        if not (math.isfinite(self.start_epoch_s) and self.start_epoch_s >= 0):
            raise RunConfigError(f"start_epoch_s must be a Unix time >= 0, "
                                 f"got {self.start_epoch_s}")
        if self.backend not in BACKENDS:
            raise RunConfigError(f"--backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.autopilot not in AUTOPILOTS:
            raise RunConfigError(f"--autopilot must be one of {AUTOPILOTS}, got "
                                 f"{self.autopilot!r}")
        if self.autopilot != "native" and self.clock != "lockstep" and not self.companions:
            raise RunConfigError(f"--autopilot {self.autopilot} in realtime flies swarm "
                                 "follower processes (companions), or needs --clock lockstep")
        if self.companions:
            self._check_companions()
        if self.dec_policy is not None and self.autopilot != "native":
            raise RunConfigError(f"a decentralized policy flies --autopilot native only, got "
                                 f"{self.autopilot!r}")
        if self.router_port and len(self.gcs_ports) != NUM_UAVS:
            raise RunConfigError(f"a ground-station router needs {NUM_UAVS} vehicle ground-"
                                 f"station ports, got {len(self.gcs_ports)}")
        if not (math.isfinite(self.autopilot_tc_scale) and self.autopilot_tc_scale > 0):
            raise RunConfigError(f"--autopilot-tc-scale must be a positive number, got "
                                 f"{self.autopilot_tc_scale}")
        try:
            ok = len(bytes.fromhex(self.token)) == TOKEN_BYTES
        except ValueError:
            ok = False
        if not ok:
            raise RunConfigError(f"token must be {TOKEN_BYTES} bytes in hex (new_token())")

    def _check_companions(self) -> None:
        """A companion run's own settings (``companions``)."""
        if self.autopilot == "native" or self.clock != "realtime":
            raise RunConfigError("swarm follower processes fly behind an autopilot "
                                 "(--autopilot arduplane|px4) in realtime only")
        if self.speedup != 1.0:
            raise RunConfigError(f"swarm follower runs on the wall clock: --speedup must be 1 "
                                 f"with --autopilot {self.autopilot}, got {self.speedup:g}")
        if self.key_file is None:
            raise RunConfigError("swarm follower processes fly signed (its key per link): "
                                 "drop --unsigned")
        if len(self.modem_ports) != NUM_UAVS or len(self.companion_radio_ports) != NUM_UAVS:
            raise RunConfigError(f"a companion run needs {NUM_UAVS} modem and {NUM_UAVS} "
                                 "companion radio ports")

    @property
    def token_bytes(self) -> bytes:
        """The run's secret token."""
        return bytes.fromhex(self.token)

    def load_scenario(self) -> Scenario:
        """The run's scenario as a validated dataclass."""
        return scenario_from_dict(self.scenario)

    def load_episode(self) -> SitlEpisode:
        """The run's episode."""
        return episode_from_dict(self.episode)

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
        """Write as JSON, readable by the owner only (it holds the run's token)."""
        write_private(path, json.dumps(dataclasses.asdict(self), indent=2).encode())

    @classmethod
    def read(cls, path: str | Path) -> RunConfig:
        """Read a file written by :meth:`write`."""
        data = json.loads(Path(path).read_text())
        data["vehicle_ports"] = tuple(data["vehicle_ports"])
        data["gcs_ports"] = tuple(data.get("gcs_ports", ()))
        for name in ("modem_ports", "companion_radio_ports"):
            data[name] = tuple(data.get(name, ()))
        data["kill_at"] = tuple((int(n), float(t)) for n, t in data.get("kill_at", ()))
        return cls(**data)

