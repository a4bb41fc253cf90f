"""Failures a user can cause are one line, not a traceback: a summary path that cannot be
written (found before the flight), a path too long, `serial:` on a file that is not a
terminal, and the log directory deleted mid-flight."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from leader_brain.cli import main
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import load_scenario
from swarm_sitl.processes.launcher import Launcher

GCS = "udpout:127.0.0.1:9"


def _one_line(capsys: pytest.CaptureFixture[str], argv: list[str], expect: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert expect in err, err
    assert len(err) < 400


def test_an_unwritable_summary_is_refused_before_the_flight(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _one_line(capsys, ["sitl", "--summary", "/proc/self/summary.json", "--log-dir",
                       str(tmp_path / "run"), "--gcs", GCS], "cannot be written")
    assert not (tmp_path / "run" / "run.json").exists()


def test_a_path_too_long_is_one_short_line(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    long = tmp_path / ("a" * 5000)
    _one_line(capsys, ["sitl", "--log-dir", str(long), "--gcs", GCS], "File name too long")
    _one_line(capsys, ["sitl", "--summary", str(long / "s.json"), "--gcs", GCS],
              "File name too long")


def test_serial_on_a_file_that_is_not_a_terminal(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    plan = tmp_path / "plan.json"
    assert main(["fly", "--write-plan", str(plan), "--controller", "slot"]) == 0
    capsys.readouterr()
    _one_line(capsys, ["fly", "--plan", str(plan), "--link", "serial:/dev/null:57600",
                       "--controller", "slot", "--unsigned"], "/dev/null is not a terminal")


@pytest.mark.slow
def test_the_log_dir_deleted_mid_flight_is_one_line_and_the_summary_kept(
        tmp_path: Path) -> None:
    log_dir = tmp_path / "run"

    def delete(launcher: Launcher) -> None:
        tlog = log_dir / "vehicle1.tlog"
        if tlog.exists() and tlog.stat().st_size > 8000:
            shutil.rmtree(log_dir)

    flight = fly(FlightSpec(scenario=load_scenario("keep"), controller="slot", gcs_url=GCS,
                            log_dir=log_dir, duration_s=30.0), on_tick=delete)
    assert flight.disk_error is not None and "\n" not in flight.disk_error
    assert str(log_dir) in flight.disk_error
    assert flight.summary is not None and flight.summary["steps"] == 60
