"""The launcher: a dead child is named, the run fails, and no process is left behind."""

from __future__ import annotations

import os
import signal
import time

import pytest

from leader_brain.sitl_run import FlightSpec, fly
from swarm_sitl.config import load_scenario
from swarm_sitl.launcher import Launcher


def _gone(pid: int) -> bool:
    """No process (not even an unreaped zombie) has this pid any more."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_killed_vehicle_is_reported_and_everything_is_cleaned_up(tmp_path) -> None:
    pids: dict[str, int] = {}
    started = time.monotonic()

    def killer(launcher: Launcher) -> None:
        if not pids:
            pids.update({c.name: c.pid for c in launcher.children})
        victim = launcher.children[3]  # vehicle 3
        if victim.poll() is None and time.monotonic() - started > 2.0:
            os.kill(victim.pid, signal.SIGKILL)

    spec = FlightSpec(scenario=load_scenario("keep"), seed=0, controller="slot",
                      clock="realtime", speedup=1.0, duration_s=60.0,
                      gcs_url="udpout:127.0.0.1:9", log_dir=tmp_path)
    flight = fly(spec, on_tick=killer)
    assert not flight.result.ok
    assert flight.result.failed == "vehicle 3"
    assert "vehicle 3" in flight.result.message and "SIGKILL" in flight.result.message
    assert len(pids) == 8
    assert all(_gone(pid) for pid in pids.values()), pids


def test_ctrl_c_stops_every_child(tmp_path) -> None:
    pids: dict[str, int] = {}

    def interrupt(launcher: Launcher) -> None:
        pids.update({c.name: c.pid for c in launcher.children})
        if all(c.poll() is None for c in launcher.children) and len(pids) == 8:
            raise KeyboardInterrupt

    spec = FlightSpec(scenario=load_scenario("keep"), seed=0, controller="slot",
                      clock="realtime", duration_s=60.0, gcs_url="udpout:127.0.0.1:9",
                      log_dir=tmp_path)
    with pytest.raises(KeyboardInterrupt):
        fly(spec, on_tick=interrupt)
    assert all(_gone(pid) for pid in pids.values()), pids
