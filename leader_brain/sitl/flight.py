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

import json
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from follower_firmware.keys import default_key_path, load_or_create_key
from leader_brain.bridge import mission_from_scenario
from leader_brain.runtime.leader_process import LeaderConfig
from leader_brain.runtime.policy import META_FILE, shipped_policy_dir
from swarm_sitl.model.config import Scenario, scenario_to_dict, scenario_to_toml
from swarm_sitl.model.scenario import SitlEpisode, episode_to_dict, sitl_episode
from swarm_sitl.processes.faults import RunEnd
from swarm_sitl.processes.launcher import Launcher, LaunchResult, free_udp_ports
from swarm_sitl.processes.run_config import HOST, RunConfig, new_token
from swarm_sitl.processes.summary import merge_tlogs, stub_summary

DEFAULT_GCS = "udpout:127.0.0.1:14550"
LEADERS = ("process", "fly")
"""what runs the SITL leader: the leader process module, or ``swarm fly``"""
DEFAULT_CONTROLLER = "slot"
SIGNAL_EXIT = {"SIGINT": 130, "SIGTERM": 143}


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
    leader: str = "process"
    """``process``: the leader process module; ``fly``: ``swarm fly`` on the companion link,
    with its start-up checks (every sysid heard before the first decision)"""


@dataclass(frozen=True)
class Flight:
    """What a flight left behind."""

    result: LaunchResult
    log_dir: Path
    summary: dict | None
    summary_path: Path
    tlog_path: Path
    tracks_path: Path
    pilot: str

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


def fly(spec: FlightSpec, on_tick: Callable[[Launcher], None] | None = None) -> Flight:
    """Prepare, launch and supervise one flight; returns its outputs.

    ``on_tick(launcher)`` runs every supervision interval (live views, tests).
    """
    sc = spec.scenario
    policy, controller = default_pilot(spec.policy, spec.controller, sc.task)
    log_dir = Path(spec.log_dir) if spec.log_dir is not None else new_log_dir()
    log_dir.mkdir(parents=True, exist_ok=True)
    summary_path = Path(spec.summary_path) if spec.summary_path else log_dir / "summary.json"
    for stale in [summary_path, log_dir / "tracks.npy", log_dir / "run.tlog",
                  log_dir / "leader_counters.json", *log_dir.glob("autopilot*.pty"),
                  *log_dir.glob("transit_*.json")]:
        stale.unlink(missing_ok=True)
    duration = spec.duration_s if spec.duration_s is not None else sc.max_steps * sc.model.dt_s
    episode = spec.episode if spec.episode is not None else sitl_episode(sc, spec.seed)
    key_file = None
    if spec.signed:
        key_path = spec.key_file if spec.key_file is not None else default_key_path()
        load_or_create_key(key_path)
        key_file = str(key_path)
    ports = free_udp_ports(10)
    cfg = RunConfig(
        scenario=scenario_to_dict(sc), episode=episode_to_dict(episode), seed=spec.seed,
        clock=spec.clock, speedup=spec.speedup, duration_s=duration,
        radio_port=ports[0], vehicle_ports=tuple(ports[1:7]), companion_port=ports[7],
        leader_port=ports[8], launcher_port=ports[9], reply_timeout_s=spec.reply_timeout_s,
        gcs_url=spec.gcs_url, log_dir=str(log_dir), summary_path=str(summary_path),
        transit_log=spec.transit_log, backend=spec.backend,
        key_file=key_file, token=new_token(), autopilot=spec.autopilot,
        autopilot_tc_scale=spec.autopilot_tc_scale,
    )
    run_json = log_dir / "run.json"
    cfg.write(run_json)
    (log_dir / "scenario.toml").write_text(scenario_to_toml(sc))
    setup = episode.setup
    leader = LeaderConfig(
        mission=json.loads(mission_from_scenario(sc).to_json()),
        target=tuple(float(v) for v in setup.target[0]),
        obstacle=tuple(float(v) for v in setup.obstacle[0]),
        ref_heading_rad=float(setup.ref_heading_rad[0]),
        companion_url=f"udpout:{HOST}:{cfg.companion_port}", companion_bind_port=cfg.leader_port,
        clock=spec.clock,
        speedup=spec.speedup, policy=policy, controller=controller,
        transit_log=str(log_dir / "transit_leader.json") if spec.transit_log else None,
        key_file=key_file, counters_path=str(log_dir / "leader_counters.json"),
    )
    leader_json = log_dir / "leader.json"
    leader.write(leader_json)
    argv = ([sys.executable, "-m", "leader_brain.runtime.leader_process",
             "--config", str(leader_json)] if spec.leader == "process"
            else fly_argv(leader, leader_json))
    result = Launcher(cfg, run_json, argv).run(on_tick)
    parts = [log_dir / f"vehicle{i + 1}.tlog" for i in range(len(cfg.vehicle_ports))]
    tlog = log_dir / "run.tlog"
    merge_tlogs(parts, tlog)
    pilot = spec.pilot_name or pilot_name(policy, controller, sc.task)
    if not summary_path.exists():
        # The radio (the judge) died before writing one: say so, with what is known.
        end = RunEnd.INTERRUPTED if result.interrupted else RunEnd.RADIO_LOST
        summary_path.write_text(json.dumps(
            stub_summary(end.value, result.message.splitlines()[0]), indent=2) + "\n")
    summary = json.loads(summary_path.read_text())
    summary["pilot"] = pilot
    if result.interrupted is not None and summary["outcome"] == RunEnd.INTERRUPTED:
        # The radio saw the launcher's SIGTERM; the user's signal is the one to name.
        summary["reason"] = str(summary["reason"]).replace("SIGTERM", result.interrupted)
    try:
        summary["leader"] = json.loads((log_dir / "leader_counters.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        summary["leader"] = None  # the leader wrote no counters (killed before its end)
    if isinstance(summary["leader"], dict) and isinstance(summary["bad_packets"], int):
        summary["bad_packets"] += int(summary["leader"].get("bad_packets", 0))
    summary_path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    return Flight(result, log_dir, summary, summary_path, tlog, log_dir / "tracks.npy", pilot)
