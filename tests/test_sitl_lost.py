"""Lost or hung: a stopped radio, a stop signal while the children start, a port taken
before its child binds it, and `swarm sitl` itself killed (docs/sitl.md, "Faults")."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from leader_brain.sitl import flight as flight_module
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import load_scenario
from swarm_sitl.processes import launcher as launcher_module
from swarm_sitl.processes.launcher import Launcher

pytestmark = pytest.mark.slow

GCS = "udpout:127.0.0.1:9"
TLOG_BYTES_AT_FAULT = 8000
"""vehicle 1's tlog this big: the flight is well under way"""
SWARM = [sys.executable, "-m", "leader_brain.cli"]


def _spec(tmp_path: Path, clock: str = "lockstep", duration_s: float = 40.0) -> FlightSpec:
    return FlightSpec(scenario=load_scenario("keep"), seed=0, controller="slot", clock=clock,
                      speedup=4.0, gcs_url=GCS, log_dir=tmp_path, reply_timeout_s=4.0,
                      duration_s=duration_s)


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_a_stopped_radio_ends_the_run_with_radio_lost_and_its_summary(tmp_path: Path,
                                                                      clock: str) -> None:
    stopped: list[float] = []

    def tick(launcher: Launcher) -> None:
        tlog = tmp_path / "vehicle1.tlog"
        if not stopped and tlog.exists() and tlog.stat().st_size > TLOG_BYTES_AT_FAULT:
            os.kill(launcher.radio.pid, signal.SIGSTOP)
            stopped.append(time.monotonic())
        # the old launcher waited forever: fail instead of hanging the suite
        assert not stopped or time.monotonic() - stopped[0] < 60, "the stopped radio hung it"

    flight = fly(_spec(tmp_path, clock), on_tick=tick)
    assert stopped and time.monotonic() - stopped[0] < 30
    s = flight.summary
    assert s is not None and s["outcome"] == "radio_lost"
    assert "stopped" in str(s["reason"]) and "\n" not in str(s["reason"])
    assert isinstance(s["steps"], int) and s["steps"] > 0  # the radio's own, full summary
    assert s["vehicles_reporting"] == 6 and flight.exit_code == 1
    assert flight.tlog_path.stat().st_size > TLOG_BYTES_AT_FAULT


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_stop_while_the_children_start_stops_the_run_cleanly(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, sig: signal.Signals) -> None:
    started: list[str] = []
    start = launcher_module.Child.start

    def start_then_signal(child: launcher_module.Child, env: dict[str, str]) -> None:
        start(child, env)
        started.append(child.name)
        if len(started) == 3:
            signal.raise_signal(sig)  # in the middle of starting them

    monkeypatch.setattr(launcher_module.Child, "start", start_then_signal)
    began = time.monotonic()
    flight = fly(_spec(tmp_path))
    assert time.monotonic() - began < 40
    assert flight.result.interrupted == sig.name
    assert flight.exit_code == {signal.SIGTERM: 143, signal.SIGINT: 130}[sig]
    assert flight.summary is not None and flight.summary["outcome"] == "interrupted"
    assert len(started) == 9  # every child (the router too) was started, and every one stopped
    for pid in flight.result.pids.values():
        assert not Path(f"/proc/{pid}").exists()


def test_a_port_taken_before_its_child_binds_it_is_retried(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    thief = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    thief.bind(("127.0.0.1", 0))
    free = flight_module.free_udp_ports
    calls: list[list[int]] = []

    def racy(count: int) -> list[int]:
        ports = free(count)
        if not calls:
            ports[7] = thief.getsockname()[1]  # the companion port: taken meanwhile
        calls.append(ports)
        return ports

    monkeypatch.setattr(flight_module, "free_udp_ports", racy)
    try:
        flight = fly(_spec(tmp_path, duration_s=10.0))
    finally:
        thief.close()
    assert len(calls) == 2
    s = flight.summary
    assert s is not None and s["lost"] == [] and s["steps"] == 20, s.get("reason")
    assert flight.exit_code == 0


def test_swarm_sitl_killed_leaves_merged_tlogs_and_the_true_reason(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.Popen([*SWARM, "sitl", "--controller", "slot", "--gcs", GCS,
                             "--log-dir", str(tmp_path), "--duration", "60"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    tlog = tmp_path / "vehicle1.tlog"
    deadline = time.monotonic() + 120
    while not (tlog.exists() and tlog.stat().st_size > TLOG_BYTES_AT_FAULT):
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    summary = tmp_path / "summary.json"
    deadline = time.monotonic() + 30
    while not (tmp_path / "run.tlog").exists() or not summary.exists():
        assert time.monotonic() < deadline, "no summary and run.tlog after the kill"
        time.sleep(0.1)
    time.sleep(0.5)  # the merge may still be writing
    s = json.loads(summary.read_text())
    assert s["outcome"] == "interrupted"
    assert f"death of swarm sitl (pid {proc.pid})" in s["reason"]
    assert (tmp_path / "run.tlog").stat().st_size >= tlog.stat().st_size
    assert all((tmp_path / f"vehicle{n}.tlog").exists() for n in range(1, 7))


def _can_mount_tmpfs(tmp_path: Path) -> bool:
    probe = tmp_path / "probe"
    probe.mkdir()
    return subprocess.run(["unshare", "-rm", "sh", "-c", f"mount -t tmpfs tmpfs {probe}"],
                          capture_output=True).returncode == 0


def test_a_full_disk_gives_one_line_the_summary_on_stdout_and_flushed_tlogs(
        tmp_path: Path) -> None:
    """A 120 kB log disk (a tmpfs in a private mount namespace) fills mid-flight."""
    if not _can_mount_tmpfs(tmp_path):
        pytest.skip("no unprivileged mount namespaces here to make a tiny disk")
    disk = tmp_path / "tiny"
    disk.mkdir()
    run = disk / "run"
    script = (f"mount -t tmpfs -o size=120k tmpfs {disk} && exec {' '.join(SWARM)} sitl "
              f"--unsigned --controller slot --gcs {GCS} --log-dir {run} --duration 30")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    out = subprocess.run(["unshare", "-rm", "sh", "-c", script], capture_output=True,
                         text=True, env=env, timeout=600)
    assert out.returncode == 1
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr[-2000:]
    assert f"mounted on {disk}" in lines[0] and "No space left" in lines[0]
    assert "kept vehicle1.tlog" in lines[0]
    summary = json.loads(out.stdout)
    assert summary["steps"] == 60 and summary["vehicles_reporting"] == 6
