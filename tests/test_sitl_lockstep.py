"""Lockstep SITL flights: determinism, parity with the env rollout, summary and tlog."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from env_rollout import env_rollout
from pymavlink import mavutil

from leader_brain.cli import main
from leader_brain.runtime.policy import shipped_policy_dir
from leader_brain.sitl.flight import Flight, FlightSpec, fly
from swarm_sitl.model.config import load_scenario
from swarm_sitl.processes.summary import SUMMARY_KEYS

SEED = 3
WALL_KEYS = ("wall_time_s", "realtime_factor")


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory, keep_flight_seed3: Flight) -> list:
    """The same seeded lockstep flight, twice, with the GCS pointed at a dead port: the
    session's (conftest.py, which other tests compare with too) and one flown here."""
    spec = FlightSpec(scenario=load_scenario("keep"), seed=SEED, controller="slot",
                      gcs_url="udpout:127.0.0.1:9", log_dir=tmp_path_factory.mktemp("b"))
    flight = fly(spec)
    assert flight.result.ok, flight.result.message
    return [keep_flight_seed3, flight]


def test_same_seed_gives_the_same_flight(flights: list) -> None:
    a, b = flights
    assert np.array_equal(np.load(a.tracks_path), np.load(b.tracks_path))
    strip = lambda s: {k: v for k, v in s.items() if k not in WALL_KEYS}  # noqa: E731
    assert strip(a.summary) == strip(b.summary)


def test_flight_matches_the_env_rollout(flights: list) -> None:
    """Identical: start state, noise, step count, outcome. Positions within 1 mm (float32
    on the MAVLink wire is the only difference), headings within 1e-4 rad."""
    _assert_matches(flights[0], *env_rollout(SEED))


def test_a_crosswind_flight_matches_the_env_rollout(tmp_path: Path) -> None:
    """The leader's drift estimate from its own reported track is the env's: the crab
    towards the target is the same in both (and the warm-up's frozen samples are no track)."""
    wind = ("noise.wind_x_mps=-4.0",)
    spec = FlightSpec(scenario=load_scenario("keep", list(wind)), seed=SEED, controller="slot",
                      gcs_url="udpout:127.0.0.1:9", log_dir=tmp_path)
    flight = fly(spec)
    assert flight.result.ok, flight.result.message
    _assert_matches(flight, *env_rollout(SEED, wind))


def _assert_matches(flight: Flight, env: np.ndarray, outcome: str) -> None:
    sitl = np.load(flight.tracks_path)
    assert sitl.shape == env.shape
    assert flight.summary["outcome"] == outcome
    assert np.array_equal(sitl[0], env[0])
    assert np.abs(sitl[..., :2] - env[..., :2]).max() < 1e-3
    dpsi = np.angle(np.exp(1j * (sitl[..., 2] - env[..., 2])))
    assert np.abs(dpsi).max() < 1e-4


def test_summary_has_the_required_fields(flights: list) -> None:
    s = flights[0].summary
    assert set(SUMMARY_KEYS) <= set(s)
    assert s["reached_target"] is True and s["outcome"] == "success"
    assert s["collisions"] == 0 and s["comm_failures"] == 0
    assert s["transmissions"] > 0 and s["bad_packets"] == 0
    assert s["sim_time_s"] == pytest.approx(s["steps"] * 0.5)
    assert s["vehicles_reporting"] == 6


def test_tlog_is_readable_by_mavlogdump(flights: list) -> None:
    tool = Path(sys.executable).with_name("mavlogdump.py")
    out = subprocess.run([sys.executable, str(tool), "--types", "GLOBAL_POSITION_INT",
                          str(flights[0].tlog_path)], capture_output=True, text=True,
                         check=True, timeout=60).stdout
    lines = [line for line in out.splitlines() if "GLOBAL_POSITION_INT" in line]
    assert len(lines) > 6 * flights[0].summary["steps"] // 2
    # six distinct vehicles: mavlogdump prints no sysid, so count distinct start positions
    firsts = {line.split("lat : ")[1].split(",")[0] for line in lines[:12]}
    assert len(firsts) >= 6


def test_tlog_is_stamped_on_the_epoch_in_send_order(flights: list) -> None:
    """Start time plus simulation time, so log tools show the flight's date, not 1970; and
    no gaps in any vehicle's sequence numbers (one counter per link)."""
    start_s = json.loads((flights[0].log_dir / "run.json").read_text())["start_epoch_s"]
    assert abs(start_s - time.time()) < 3600  # flown by this test session
    log = mavutil.mavlink_connection(str(flights[0].tlog_path))
    stamps, last_seq, gaps = [], {}, 0
    while (msg := log.recv_match()) is not None:
        stamps.append(msg._timestamp)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        gaps += src in last_seq and msg.get_seq() != (last_seq[src] + 1) % 256
        last_seq[src] = msg.get_seq()
    log.close()
    assert len(stamps) > 1000 and sorted(last_seq) == [(k, 1) for k in range(1, 7)]
    assert gaps == 0
    assert stamps == sorted(stamps)
    flown_s = flights[0].summary["sim_time_s"] + 2 * 0.5  # and the firmware's warm-up
    assert stamps[0] == pytest.approx(start_s, abs=0.5)
    assert stamps[-1] == pytest.approx(start_s + flown_s, abs=1.0)
    tool = Path(sys.executable).with_name("mavlogdump.py")
    first = subprocess.run([sys.executable, str(tool), "--types", "HEARTBEAT",
                            str(flights[0].tlog_path)], capture_output=True, text=True,
                           check=True, timeout=60).stdout.splitlines()[0]
    assert first.startswith(time.strftime("%Y-%m-%d", time.localtime(start_s))), first


def test_monitor_replays_the_tlog_one_row_per_vehicle(flights: list, capsys) -> None:
    assert main(["monitor", "--link", str(flights[0].tlog_path), "--once", "--speed", "0"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()
            if line.strip()[:1].isdigit()]
    assert [int(r[0]) for r in rows] == [1, 2, 3, 4, 5, 6]
    assert rows[0][1] == "leader" and all(r[1] == "follower" for r in rows[1:])
    assert all(r[2] == "GUIDED" for r in rows)
    hops = [int(r[7]) for r in rows]
    assert hops[0] == 0 and all(1 <= h <= 2 for h in hops[1:])
    # the leader ends inside the target circle, as the summary says
    leader = json.loads((flights[0].log_dir / "leader.json").read_text())
    x, y = float(rows[0][3]), float(rows[0][4])
    assert np.hypot(x - leader["target"][0], y - leader["target"][1]) <= leader["target"][2] + 1


def test_sitl_command_rejects_bad_input_in_one_line(capsys, tmp_path: Path) -> None:
    """Issue 9's cases too: each fails at once, before any process starts or file is made."""
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    policy = tmp_path / "policy"
    shutil.copytree(shipped_policy_dir("keep"), policy)
    (policy / "weights.npz").write_bytes(b"not an npz archive")
    for argv in (["sitl", "--speedup", "0"], ["sitl", "--duration", "-3"],
                 ["sitl", "--set", "comm.nope=1"], ["sitl", "--policy", "/no/such/policy"],
                 ["sitl", "--gcs", "tcp:1.2.3.4:5"], ["sitl", "--seed", "-1"],
                 ["sitl", "--log-dir", str(a_file)], ["sitl", "--log-dir", str(a_file / "d")],
                 ["sitl", "--summary", str(tmp_path / "missing" / "s.json")],
                 ["sitl", "--summary", str(tmp_path)], ["sitl", "--policy", str(policy)],
                 ["sitl", "--clock", "realtime", "--speedup", "1e9"],
                 ["sitl", "--speedup", "nan"]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("swarm sitl: error:"), (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "policy"]
