"""``swarm sitl --autopilot arduplane|px4`` in realtime runs what deploys: a ``swarm follower``
process per UAV on its airframe's serial port, ``swarm fly`` as the leader, the radio
medium between the followers' mesh radios; nothing of the SITL between them."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from follower_firmware.keys import load_or_create_set
from follower_firmware.link import mavlink
from leader_brain.commands import scenario_from_args
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import Scenario, scenario_to_dict
from swarm_sitl.model.scenario import episode_to_dict, sitl_episode
from swarm_sitl.processes.launcher import Launcher
from swarm_sitl.processes.run_config import RunConfig, RunConfigError, new_token

SHORT = ("randomization.enabled=false", "target.y_m=-250")
"""the target 150 m ahead of the leader's start: about 8 s of flight"""


def companion_config(sc: Scenario, log_dir: Path, **change: object) -> RunConfig:
    """A companion run's settings (ports are never bound here), with ``change`` laid over."""
    settings: dict[str, object] = dict(
        scenario=scenario_to_dict(sc), seed=0, episode=episode_to_dict(sitl_episode(sc, 0)),
        clock="realtime", speedup=1.0, duration_s=10.0, radio_port=1,
        vehicle_ports=(2,) * 6, companion_port=3, leader_port=4,
        gcs_url="udpout:127.0.0.1:9", log_dir=str(log_dir),
        summary_path=str(log_dir / "summary.json"), autopilot="px4",
        key_file=str(log_dir / "swarm.key"), token=new_token(), companions=True,
        modem_ports=(5,) * 6, companion_radio_ports=(6,) * 6)
    settings.update(change)
    return RunConfig(**settings)  # type: ignore[arg-type]


def _flags(words: list[str]) -> dict[str, str]:
    """``--name value`` and ``--name=value`` pairs of a command line."""
    out, rest = {}, iter(words)
    for word in rest:
        name, eq, value = word.partition("=")
        out[name] = value if eq else next(rest, "")
    return out


def _cmdline(pid: int) -> list[str]:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().decode().split("\0")[:-1]
    except OSError:
        return []


@pytest.mark.slow  # a realtime flight: its wall time is the flight's (25 s)
def test_the_autopilot_mode_flies_swarm_follower_processes_to_the_target(tmp_path) -> None:
    """The followers are ``swarm follower`` processes (their command lines, read from /proc
    while they fly), on the airframes' ptys, with UDP mesh radios on 127.0.0.1; the leader
    is ``swarm fly``; no SITL vehicle process runs; the swarm reaches the target; and a
    ground station on the run's aggregate link hears every follower's position."""
    key = tmp_path / "keys" / "swarm.key"
    key.parent.mkdir()
    load_or_create_set(key)  # a private key set: another run's replay state is not ours
    seen: dict[str, list[str]] = {}
    station = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    station.bind(("127.0.0.1", 0))
    station.setblocking(False)
    parser = mavlink.MAVLink(None)
    positions: dict[int, int] = {}

    def listen() -> None:
        while True:
            try:
                data = station.recv(65536)
            except BlockingIOError:
                return
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "GLOBAL_POSITION_INT":
                    positions[msg.get_srcSystem()] = positions.get(msg.get_srcSystem(), 0) + 1

    def record(launcher: Launcher) -> None:
        listen()
        for child in [*launcher.children, *launcher.companions]:
            if child.name not in seen and child.proc is not None:
                line = _cmdline(child.pid)
                if line:
                    seen[child.name] = line

    spec = FlightSpec(scenario=scenario_from_args("keep", SHORT), seed=0, clock="realtime",
                      autopilot="arduplane", leader="fly", key_file=key, duration_s=40.0,
                      log_dir=tmp_path / "run",
                      gcs_url=f"udpout:127.0.0.1:{station.getsockname()[1]}")
    try:
        flight = fly(spec, on_tick=record)
        listen()
    finally:
        station.close()
    assert flight.summary is not None, flight.result.message
    assert flight.summary["reached_target"], (flight.summary["outcome"], flight.reason)
    assert flight.exit_code == 0, flight.reason
    for sysid in range(1, 7):
        line = seen[f"follower {sysid}"]
        assert line[1:4] == ["-m", "leader_brain.cli", "follower"], line
        flags = _flags(line[4:])
        assert flags["--sysid"] == str(sysid) and flags["--autopilot"] == "arduplane"
        assert flags["--autopilot-link"] == \
            f"serial:{tmp_path / 'run' / f'autopilot{sysid}.tty'}:921600"
        assert flags["--radio"].startswith("udp:127.0.0.1:")
        assert flags["--radio-peer"].startswith("127.0.0.1:")
        assert ("--leader-link" in flags) == (sysid == 1)
        assert flags["--gcs"].startswith("udpin:127.0.0.1:") and "--gcs-peer" in flags
        assert flags["--home"].count(",") == 2 and "--key-file" in flags
        log = (tmp_path / "run" / f"follower{sysid}.log").read_text()
        assert f"swarm follower {sysid}: signing clock from GPS time" in log
        assert "reporting; radio udp:127.0.0.1:" in log and "flying" in log
    assert seen["leader"][1:4] == ["-m", "leader_brain.cli", "fly"]
    modules = {line[2] for name, line in seen.items() if not name.startswith("follower")
               and name != "leader"}
    assert modules == {"swarm_sitl.processes.air_radio", "swarm_sitl.processes.air_node"}
    assert sorted(positions) == [1, 2, 3, 4, 5, 6], positions
    assert min(positions.values()) >= 5, positions  # a stream, not one stray report
    assert flight.summary["leader"]["decisions"] > 0
    # run.tlog: what the followers sent the ground station (the router kept their logs)
    assert flight.tlog_path.stat().st_size > 0
    log = mavutil.mavlink_connection(str(flight.tlog_path))
    heartbeats: dict[int, int] = {}
    while (msg := log.recv_match(type="HEARTBEAT")) is not None:
        heartbeats[msg.get_srcSystem()] = heartbeats.get(msg.get_srcSystem(), 0) + 1
    log.close()
    assert sorted(heartbeats) == [1, 2, 3, 4, 5, 6], heartbeats


def test_a_companion_run_is_realtime_signed_and_on_the_wall_clock(keep, tmp_path) -> None:
    """What the deployable processes need is checked in one line each."""
    companion_config(keep, tmp_path)  # as swarm sitl writes it: accepted
    with pytest.raises(RunConfigError, match="needs --clock lockstep"):
        companion_config(keep, tmp_path, companions=False)
    for change, says in (({"speedup": 2.0}, "--speedup must be 1"),
                         ({"key_file": None}, "fly signed"),
                         ({"modem_ports": ()}, "needs 6 modem"),
                         ({"clock": "lockstep"}, "in realtime only")):
        with pytest.raises(RunConfigError, match=says):
            companion_config(keep, tmp_path, **change)
    proc = subprocess.run([sys.executable, "-m", "leader_brain.cli", "sitl", "--autopilot",
                           "px4", "--speedup", "2"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "--speedup 2: swarm follower processes" in lines[0], lines
