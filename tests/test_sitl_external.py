"""`swarm sitl --leader external` waits for the `swarm fly` the user starts, as the pre-flight
checklist of docs/deployment.md has it: a dry run there prints the setpoints, and stopping
the leader puts every follower in FBWB, then CIRCLE."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


def _external_run(tmp_path: Path, fly_extra: list[str]) -> tuple[str, dict]:
    """Start the run, start the printed `swarm fly` (plus ``fly_extra``); (its stdout,
    the run's summary)."""
    env = dict(os.environ, SWARM_KEY_FILE=str(tmp_path / "key"))
    run_dir = tmp_path / "run"
    sitl = subprocess.Popen(
        [sys.executable, "-m", "leader_brain.cli", "sitl", "--leader", "external",
         "--duration", "12", "--controller", "slot", "--gcs-tcp", "0", "--gcs-udp", "0",
         "--gcs", "udpout:127.0.0.1:9", "--log-dir", str(run_dir)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        assert sitl.stdout is not None
        first = sitl.stdout.readline()
        assert first.startswith("swarm sitl: waiting for the leader"), first
        words = shlex.split(sitl.stdout.readline())
        assert words[:2] == ["swarm", "fly"], words
        t0 = time.monotonic()
        fly = subprocess.run([sys.executable, "-m", "leader_brain.cli", *words[1:],
                              *fly_extra], capture_output=True, text=True, env=env,
                             timeout=120)
        assert fly.returncode == 0, fly.stderr
        assert time.monotonic() - t0 < 100
        rest, _ = sitl.communicate(timeout=120)
        # a leader that stops mid-run is a lost process (exit 1); the run flies on to the
        # followers' failsafe and ends there, as with a real leader lost
        assert sitl.returncode == 1, rest
        assert "swarm sitl: leader process lost" in rest, rest
    finally:
        if sitl.poll() is None:
            sitl.kill()
            sitl.wait()
    return fly.stdout, json.loads((run_dir / "summary.json").read_text())


def test_a_dry_run_on_the_printed_link_shows_every_setpoint_it_would_send(tmp_path) -> None:
    out, summary = _external_run(tmp_path, ["--dry-run", "--decisions", "4"])
    assert "heard sysids [1, 2, 3, 4, 5, 6]" in out and "DRY RUN, no setpoints sent" in out
    shown = [line for line in out.splitlines() if line.startswith("dry-run t=")]
    assert {line.split("sysid ")[1].split(":")[0] for line in shown} == {str(k)
                                                                       for k in range(1, 7)}
    assert len(shown) == 4 * 6
    # nothing was sent: no vehicle ever had a setpoint (so none had a leader to lose)
    assert all(v["setpoints_applied"] == 0 for v in summary["vehicles"].values())


def test_stopping_the_external_leader_sends_every_follower_to_fbwb_then_circle(
        tmp_path) -> None:
    _, summary = _external_run(tmp_path, ["--decisions", "6"])  # 3 s of flight, then stop
    vehicles = summary["vehicles"].values()
    assert all(v["setpoints_applied"] > 0 for v in vehicles)
    for v in vehicles:
        assert v["mode"] == "CIRCLE"
        assert v["circle_at_ms"] - v["fbwb_at_ms"] == pytest.approx(3500, abs=600)
