"""The launcher: Ctrl-C or its own death leaves no process behind (faults: test_sitl_faults)."""

from __future__ import annotations

import os
import subprocess
import sys
import time

from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import load_scenario
from swarm_sitl.processes.launcher import Launcher


def _gone(pid: int) -> bool:
    """No process (not even an unreaped zombie) has this pid any more."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_ctrl_c_stops_every_child(tmp_path) -> None:
    pids: dict[str, int] = {}

    def interrupt(launcher: Launcher) -> None:
        pids.update({c.name: c.pid for c in launcher.children})
        if all(c.poll() is None for c in launcher.children) and len(pids) == 8:
            raise KeyboardInterrupt

    spec = FlightSpec(scenario=load_scenario("keep"), seed=0, controller="slot",
                      clock="realtime", duration_s=60.0, gcs_url="udpout:127.0.0.1:9",
                      log_dir=tmp_path)
    flight = fly(spec, on_tick=interrupt)
    assert flight.result.interrupted == "SIGINT" and flight.exit_code == 130
    assert flight.summary is not None and flight.summary["outcome"] == "interrupted"
    assert all(_gone(pid) for pid in pids.values()), pids


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_children_die_with_a_killed_launcher(tmp_path) -> None:
    """Even SIGKILL of ``swarm sitl`` itself (no cleanup code runs) leaves no orphans."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "leader_brain.cli", "sitl", "--clock", "realtime",
         "--duration", "60", "--controller", "slot", "--gcs", "udpout:127.0.0.1:9",
         "--log-dir", str(tmp_path)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    children: list[int] = []
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and len(children) < 9:
        time.sleep(0.2)
        with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as fh:
            children = [int(p) for p in fh.read().split()]
    assert len(children) == 9  # radio, six vehicles, leader, ground-station router
    time.sleep(1.0)
    proc.kill()
    proc.wait()
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(_running(p) for p in children):
        time.sleep(0.1)
    assert not any(_running(p) for p in children)
