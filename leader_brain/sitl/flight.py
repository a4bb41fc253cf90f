"""One SITL flight from Python: prepare the run directory, launch, collect the outputs.

Used by ``swarm sitl``, ``swarm demo`` and ``swarm bench sitl``. The run directory holds
``run.json`` (what every simulator process reads), ``leader.json`` (the leader process's
mission and episode), ``scenario.toml``, one log per process, per-vehicle ``.tlog`` files
merged into ``run.tlog``, ``tracks.npy`` (true states per decision step) and the summary.

Every ending leaves the summary and ``run.tlog``: the radio writes the summary (also when a
process was lost, or on Ctrl-C); if the radio itself died, a summary that says so is
written here. :attr:`Flight.exit_code` and :attr:`Flight.reason` tell the command how the
run ended.
"""

from __future__ import annotations

import errno
import json
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from follower_firmware.dec_actor import is_dec_policy
from follower_firmware.keys import default_key_path, load_or_create_set
from leader_brain.bridge import mission_from_scenario
from leader_brain.runtime.leader_process import LeaderConfig
from leader_brain.runtime.policy import META_FILE, shipped_policy_dir
from leader_brain.sitl.companions import (
    companion_argvs,
    companion_mission,
    fly_companion_argv,
)
from swarm_sitl.model.config import Scenario, scenario_to_dict, scenario_to_toml
from swarm_sitl.model.scenario import SitlEpisode, episode_to_dict, sitl_episode
from swarm_sitl.processes.faults import RunEnd
from swarm_sitl.processes.launcher import Launcher, LaunchResult, free_udp_ports
from swarm_sitl.processes.run_config import HOST, RunConfig, new_token
from swarm_sitl.processes.summary import merge_tlogs, stub_summary

DEFAULT_GCS = "udpout:127.0.0.1:14550"
LEADERS = ("process", "fly", "external")
"""what runs the SITL leader: the leader process module, ``swarm fly`` started by the run, or
``swarm fly`` that the user starts (the run waits for it on the companion link it prints)"""
EXTERNAL_WAIT_S = 45.0
"""how soon an external leader must be started (the radio waits a minute for the vehicles,
and the leader's vehicle says hello only once its leader has)"""
DEFAULT_CONTROLLER = "slot"
SIGNAL_EXIT = {"SIGINT": 130, "SIGTERM": 143}
PORT_ATTEMPTS = 3
"""runs started on fresh ports when a chosen one was taken before its child bound it"""


@dataclass(frozen=True)
class FlightSpec:
    """What to fly."""

    scenario: Scenario
    seed: int = 0
    clock: str = "lockstep"
    speedup: float = 1.0
    duration_s: float | None = None
    """None: the scenario's max_steps"""
    policy: str | None = None
    controller: str | None = None
    pilot_name: str | None = None
    """how the summary and the plots name the pilot, as the user gave it (``policy
    runs/x``); None: :func:`pilot_name` of the policy or controller flown"""
    gcs_url: str = DEFAULT_GCS
    log_dir: Path | None = None
    summary_path: Path | None = None
    transit_log: bool = False
    episode: SitlEpisode | None = None
    """the episode of ``seed`` (``swarm_sitl.model.scenario.sitl_episode``), if already derived"""
    backend: str = "kinematic"
    """each vehicle's physics (``swarm_sitl.backends.BACKENDS``)"""
    signed: bool = True
    """MAVLink 2 signing on every link (off only to measure what it costs)"""
    key_file: Path | None = None
    """the swarm key (created on first use); None: ``follower_firmware.keys`` default"""
    autopilot: str = "native"
    """``follower_firmware.autopilot.AUTOPILOTS``: what each vehicle's firmware flies through"""
    autopilot_tc_scale: float = 1.0
    """the personalities' attitude loops this many times slower than their defaults"""
    reply_timeout_s: float = 10.0
    """lockstep: wall seconds a process may take to answer before it counts as hung"""
    gcs_tcp_base: int = 0
    """vehicle sysid N's own TCP endpoint is this + 10 (N - 1) (``swarm sitl``: 5760, as
    ArduPilot SITL); 0: none"""
    gcs_udp_base: int = 0
    """vehicle sysid N's own UDP endpoint is this + N (``swarm sitl``: 14560); 0: none"""
    leader: str = "process"
    """``process``: the leader process module; ``fly``: ``swarm fly`` on the companion link,
    with its start-up checks (every sysid heard before the first decision); ``external``: no
    leader is started, ``fly``'s ``announce`` is told the ``swarm fly`` command to run"""
    end_on: str = "none"
    """``swarm_sitl.processes.run_config.END_ON``: ``comm_failure`` ends the flight on a
    split swarm, as the env does"""
    kill_at: tuple[tuple[int, float], ...] = ()
    """fault drill: (sysid, flight time s) of each vehicle killed then"""


@dataclass(frozen=True)
class Flight:
    """What a flight left behind."""

    result: LaunchResult
    log_dir: Path
    summary: dict[str, Any] | None
    summary_path: Path
    tlog_path: Path
    tracks_path: Path
    pilot: str
    disk_error: str | None = None
    """one line when the log directory's disk failed (full): what it is and what was kept;
    the summary was then not written (:attr:`summary` holds it)"""

    @property
    def reason(self) -> str | None:
        """One line on why the run did not simply fly to its outcome; None if it did."""
        if self.summary is not None and self.summary.get("reason"):
            return str(self.summary["reason"])
        return None if self.result.ok else self.result.message.splitlines()[0]

    @property
    def exit_code(self) -> int:
        """0 for a flight without faults (whatever its outcome), 130/143 when a signal
        stopped it, 1 when a process was lost or the radio failed."""
        if self.result.interrupted is not None:
            return SIGNAL_EXIT.get(self.result.interrupted, 1)
        return 0 if self.result.ok and self.reason is None else 1


def default_pilot(policy: str | None, controller: str | None,
                  task: str = "keep") -> tuple[str | None, str | None]:
    """The task's shipped policy if it exists and nothing was chosen, else ``slot``."""
    if policy is None and controller is None:
        shipped = shipped_policy_dir(task)
        if (shipped / META_FILE).exists():
            return str(shipped), None
        return None, DEFAULT_CONTROLLER
    return policy, controller


def pilot_name(policy: str | None, controller: str | None, task: str = "keep") -> str:
    """The pilot in a line or a plot title: the shipped policy by its task, not its path."""
    if policy is None:
        return f"controller {controller}"
    if Path(policy) == shipped_policy_dir(task):
        return f"shipped {task} policy"
    return f"policy {policy}"


def disk_line(exc: OSError, log_dir: Path) -> str:
    """One line on a failed log disk: its mount point, the error, and the logs kept."""
    mount = log_dir.absolute()
    while not os.path.ismount(mount) and mount != mount.parent:
        mount = mount.parent
    kept = sorted(p.name for p in log_dir.glob("*.tlog") if p.stat().st_size > 0)
    return (f"the disk of {log_dir} (mounted on {mount}) failed: {exc.strerror or exc}; kept "
            f"{', '.join(kept) or 'no tlog'} as flushed so far, the summary was not written")


def new_log_dir(root: Path = Path("runs")) -> Path:
    """A fresh ``runs/sitl-YYYYmmdd-HHMMSS[-n]`` directory."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    for n in range(1000):
        path = root / (f"sitl-{stamp}" + (f"-{n}" if n else ""))
        if not path.exists():
            path.mkdir(parents=True)
            return path
    raise FileExistsError(f"could not create a fresh run directory under {root}")


def fly_argv(leader: LeaderConfig, plan: Path) -> list[str]:
    """``swarm fly`` as the SITL leader: the run's ``leader.json`` is its plan; in lockstep
    it decides on the first marker once all six are heard (no listening window)."""
    argv = [sys.executable, "-m", "leader_brain.cli", "fly", "--plan", str(plan),
            "--link", leader.companion_url, "--bind-port", str(leader.companion_bind_port),
            "--clock", leader.clock, "--speedup", str(leader.speedup),
            "--listen-s", "0" if leader.clock == "lockstep" else "1"]
    argv += (["--policy", leader.policy] if leader.policy is not None
             else ["--controller", str(leader.controller)])
    argv += ["--unsigned"] if leader.key_file is None else ["--key-file", leader.key_file]
    if leader.counters_path is not None:
        argv += ["--counters", leader.counters_path]
    return argv


def fly(spec: FlightSpec, on_tick: Callable[[Launcher], None] | None = None,
        announce: Callable[[list[str]], None] | None = None) -> Flight:
    """Prepare, launch and supervise one flight; returns its outputs.

    ``on_tick(launcher)`` runs every supervision interval (live views, tests); with
    ``spec.leader == "external"``, ``announce(words)`` gets the ``swarm fly`` command the user
    must start, before the run starts waiting for it.
    """
    sc = spec.scenario
    policy, controller = default_pilot(spec.policy, spec.controller, sc.task)
    log_dir = Path(spec.log_dir) if spec.log_dir is not None else new_log_dir()
    log_dir.mkdir(parents=True, exist_ok=True)
    summary_path = Path(spec.summary_path) if spec.summary_path else log_dir / "summary.json"
    for stale in [summary_path, log_dir / "tracks.npy", log_dir / "run.tlog",
                  log_dir / "leader_counters.json", *log_dir.glob("autopilot*.pty"),
                  *log_dir.glob("autopilot*.tty"),
                  *log_dir.glob("times_*.json"),
                  *log_dir.glob("transit_*.json")]:
        stale.unlink(missing_ok=True)
    duration = spec.duration_s if spec.duration_s is not None else sc.max_steps * sc.model.dt_s
    episode = spec.episode if spec.episode is not None else sitl_episode(sc, spec.seed)
    key_file = None
    if spec.signed:
        key_path = spec.key_file if spec.key_file is not None else default_key_path()
        load_or_create_set(key_path)  # the ground key and one link key per UAV
        key_file = str(key_path)
    (log_dir / "scenario.toml").write_text(scenario_to_toml(sc))
    for attempt in range(1, PORT_ATTEMPTS + 1):
        # Ports free a moment ago may be taken before a child binds them (another run
        # starting at once): that child exits PORT_TAKEN_EXIT before anything flew, and the
        # run starts again on fresh ports.
        ports = free_udp_ports(29)
        # behind an autopilot in realtime the UAVs are swarm follower processes (companions)
        companions = spec.autopilot != "native" and spec.clock == "realtime"
        cfg = RunConfig(
            scenario=scenario_to_dict(sc), episode=episode_to_dict(episode), seed=spec.seed,
            clock=spec.clock, speedup=spec.speedup, duration_s=duration,
            radio_port=ports[0], vehicle_ports=tuple(ports[1:7]), companion_port=ports[7],
            leader_port=ports[8], launcher_port=ports[9], reply_timeout_s=spec.reply_timeout_s,
            gcs_url=spec.gcs_url, log_dir=str(log_dir), summary_path=str(summary_path),
            transit_log=spec.transit_log, backend=spec.backend,
            key_file=key_file, token=new_token(), autopilot=spec.autopilot,
            router_port=ports[10], gcs_ports=tuple(ports[11:17]),
            companions=companions, modem_ports=tuple(ports[17:23]) if companions else (),
            companion_radio_ports=tuple(ports[23:29]) if companions else (),
            gcs_tcp_base=spec.gcs_tcp_base, gcs_udp_base=spec.gcs_udp_base,
            autopilot_tc_scale=spec.autopilot_tc_scale,
            end_on=spec.end_on, kill_at=spec.kill_at,
            dec_policy=policy if policy is not None and is_dec_policy(policy) else None,
        )
        run_json = log_dir / "run.json"
        cfg.write(run_json)
        setup = episode.setup
        tx, ty, tz = (float(v) for v in setup.target[0])
        ox, oy, orad = (float(v) for v in setup.obstacle[0])
        leader = LeaderConfig(
            mission=companion_mission(sc) if companions
            else json.loads(mission_from_scenario(sc).to_json()),
            target=(tx, ty, tz),
            obstacle=(ox, oy, orad),
            ref_heading_rad=float(setup.ref_heading_rad[0]),
            companion_url=f"udpout:{HOST}:{cfg.companion_port}",
            companion_bind_port=cfg.leader_port, clock=spec.clock,
            speedup=spec.speedup, policy=policy, controller=controller,
            transit_log=str(log_dir / "transit_leader.json") if spec.transit_log else None,
            key_file=key_file, counters_path=str(log_dir / "leader_counters.json"),
            times_path=str(log_dir / "times_leader.json"),
            planned=tuple(tuple(float(v) for v in row) for row in setup.state[0, 1:]),
        )
        leader_json = log_dir / "leader.json"
        leader.write(leader_json)
        argv: list[str] = [sys.executable, "-m", "leader_brain.runtime.leader_process",
                           "--config", str(leader_json)]
        if companions:
            if spec.leader == "process":
                raise ValueError("swarm follower processes fly with swarm fly as the leader "
                                 "(--leader fly or external), not the leader process")
            argv = fly_companion_argv(leader, leader_json, cfg)
        elif spec.leader != "process":
            argv = fly_argv(leader, leader_json)
        leader_argv: list[str] | None = argv
        if spec.leader == "external":
            if announce is not None:
                announce(["swarm", *argv[3:]])  # what follows ``python -m leader_brain.cli``
            leader_argv = None  # the user starts the leader
        launcher = Launcher(cfg, run_json, leader_argv,
                            companion_argvs(cfg) if companions else ())
        try:
            result = launcher.run(on_tick)
        except OSError as exc:
            if exc.errno != errno.EADDRINUSE or attempt == PORT_ATTEMPTS:
                raise
            continue  # the launcher's own port was taken
        if not result.port_taken or attempt == PORT_ATTEMPTS:
            break
    parts = [log_dir / f"vehicle{i + 1}.tlog" for i in range(len(cfg.vehicle_ports))]
    tlog = log_dir / "run.tlog"
    disk: OSError | None = None
    try:
        merge_tlogs(parts, tlog)
    except OSError as exc:
        disk = exc  # a full disk: the per-vehicle tlogs stay, as flushed
    pilot = spec.pilot_name or pilot_name(policy, controller, sc.task)
    if launcher.summary_text is None and summary_path.exists():
        summary = json.loads(summary_path.read_text())
    elif launcher.summary_text is not None:
        summary = json.loads(launcher.summary_text)  # the radio could not write it
    else:
        # The radio (the judge) died before writing one: say so, with what is known.
        end = RunEnd.INTERRUPTED if result.interrupted else RunEnd.RADIO_LOST
        summary = stub_summary(end.value, result.message.splitlines()[0])
    summary["pilot"] = pilot
    if result.helpers_lost:  # the flight went on; the ground station lost its view
        summary["helpers_lost"] = dict(result.helpers_lost)
    if result.failed == "radio" and summary["outcome"] == RunEnd.INTERRUPTED:
        # the launcher woke a stopped (hung) radio to write this: the run's end is the radio's
        summary["outcome"], summary["reason"] = RunEnd.RADIO_LOST.value, result.message
    elif result.interrupted is not None and summary["outcome"] == RunEnd.INTERRUPTED:
        # The radio saw the launcher's SIGTERM; the user's signal is the one to name.
        summary["reason"] = str(summary["reason"]).replace("SIGTERM", result.interrupted)
    try:
        summary["leader"] = json.loads((log_dir / "leader_counters.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        summary["leader"] = None  # the leader wrote no counters (killed before its end)
    if isinstance(summary["leader"], dict) and isinstance(summary["bad_packets"], int):
        summary["bad_packets"] += int(summary["leader"].get("bad_packets", 0))
    try:
        summary_path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    except OSError as exc:
        disk = disk or exc
        summary_path.unlink(missing_ok=True)  # no half a summary
    if disk is not None:
        return Flight(result, log_dir, summary, summary_path, tlog, log_dir / "tracks.npy",
                      pilot, disk_error=disk_line(disk, log_dir))
    return Flight(result, log_dir, summary, summary_path, tlog, log_dir / "tracks.npy", pilot)
