"""Faults in a SITL run (docs/sitl.md): a dead follower leaves the others flying, a
dead or hung leader puts every vehicle in failsafe, and any stop writes the summary and
flushes every tlog, with no process left behind."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from leader_brain.sitl.flight import Flight, FlightSpec, fly
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.outcome import OUTCOME_NAMES, judge_states
from swarm_sitl.processes.launcher import Launcher

pytestmark = pytest.mark.slow

FS_SHORT_S = 1.5
"""the firmware's setpoint-loss failsafe (FBWB)"""
STEP_S = 0.5
TLOG_BYTES_AT_KILL = 8000
"""vehicle 1's tlog (flushed every step, ~290 bytes each) this big: the flight is ~25 steps in"""
GCS = "udpout:127.0.0.1:9"


def _gone(pid: int) -> bool:
    """No process (not even an unreaped zombie) has this pid any more."""
    return not Path(f"/proc/{pid}").exists()


def _fault_at(log_dir: Path, victim: str, sig: signal.Signals,
              pids: dict[str, int]) -> Callable[[Launcher], None]:
    """An on_tick that sends ``sig`` to ``victim`` once the flight is well under way."""
    def tick(launcher: Launcher) -> None:
        pids.update({c.name: c.pid for c in launcher.children})
        tlog = log_dir / "vehicle1.tlog"
        if "sent" not in pids and tlog.exists() and tlog.stat().st_size > TLOG_BYTES_AT_KILL:
            os.kill(pids[victim], sig)
            pids["sent"] = 1
    return tick


def _fly_with_fault(tmp_path: Path, victim: str, sig: signal.Signals, clock: str = "lockstep",
                    speedup: float = 1.0) -> tuple[Flight, dict[str, int]]:
    pids: dict[str, int] = {}
    spec = FlightSpec(scenario=load_scenario("keep"), seed=0, controller="slot", clock=clock,
                      speedup=speedup, gcs_url=GCS, log_dir=tmp_path, reply_timeout_s=4.0)
    flight = fly(spec, on_tick=_fault_at(tmp_path, victim, sig, pids))
    assert "sent" in pids, "the flight ended before the fault"
    del pids["sent"]
    return flight, pids


def _heartbeats(tlog: Path) -> Counter[int]:
    """HEARTBEATs per system id in a tlog."""
    log = mavutil.mavlink_connection(str(tlog))
    count: Counter[int] = Counter()
    while (msg := log.recv_match(type="HEARTBEAT")) is not None:
        count[msg.get_srcSystem()] += 1
    log.close()
    return count


def _assert_everything_written(flight: Flight, pids: dict[str, int]) -> None:
    assert all(_gone(pid) for pid in pids.values()), pids
    assert flight.summary_path.exists() and flight.summary is not None
    assert flight.tlog_path.exists()
    assert flight.reason is not None and "\n" not in flight.reason


def test_dead_follower_leaves_the_others_flying(tmp_path: Path) -> None:
    flight, pids = _fly_with_fault(tmp_path, "vehicle 3", signal.SIGKILL)
    _assert_everything_written(flight, pids)
    s = flight.summary
    assert s is not None
    assert flight.result.ok and flight.exit_code == 1
    assert s["outcome"] == "vehicle_lost" and s["lost_vehicles"] == [3]
    lost_at_s = s["lost"][0]["t_s"]
    assert "SIGKILL" in s["lost"][0]["reason"] and "vehicle 3" in flight.reason
    # the other five flew on, to the flight's own outcome, long after the loss
    assert s["flight_outcome"] in OUTCOME_NAMES and s["flight_outcome"] != "running"
    assert s["end_t_s"] > lost_at_s + 10 * STEP_S
    assert s["vehicles_reporting"] == 5 and "2" not in s["vehicles"]
    assert all(v["mode"] == "GUIDED" for v in s["vehicles"].values())
    assert s["leader"]["lost_followers"] == [3]
    assert "follower sysid 3 lost" in (tmp_path / "leader.log").read_text()
    beats = _heartbeats(flight.tlog_path)
    assert all(beats[sysid] >= int(s["end_t_s"]) - 1 for sysid in (1, 2, 4, 5, 6)), beats


def test_hung_follower_is_dropped_and_the_others_fly_on(tmp_path: Path) -> None:
    flight, pids = _fly_with_fault(tmp_path, "vehicle 3", signal.SIGSTOP)
    _assert_everything_written(flight, pids)
    s = flight.summary
    assert s is not None and flight.exit_code == 1
    assert s["outcome"] == "vehicle_lost" and s["lost_vehicles"] == [3]
    assert "vehicle 3" in flight.reason
    assert s["flight_outcome"] in OUTCOME_NAMES and s["flight_outcome"] != "running"
    assert s["end_t_s"] > s["lost"][0]["t_s"] + 10 * STEP_S
    assert s["leader"]["lost_followers"] == [3]


SLACK_S = 0.11
"""a realtime substep (0.1 s) and rounding"""


def _assert_failsafe_after_leader_loss(s: dict, silent_since_s: float, loiters: bool = True,
                                       transit_s: float = SLACK_S) -> None:
    """Every vehicle went to FBWB within 1.5 s of simulation time of the leader's
    last word (its last setpoint came at most a step before, and reached the vehicle at
    most ``transit_s`` after), then, if ``loiters``, to CIRCLE, and was loitering
    when the run ended."""
    assert s["outcome"] == "leader_lost" and s["vehicles_reporting"] == 6
    for node, v in s["vehicles"].items():
        level_s = v["fbwb_at_ms"] / 1000
        assert silent_since_s - STEP_S - SLACK_S <= level_s - FS_SHORT_S \
            <= silent_since_s + transit_s, (node, v, silent_since_s)
        if loiters:
            loiter_s = v["circle_at_ms"] / 1000
            assert level_s < loiter_s <= s["end_t_s"], (node, v)
            assert v["mode"] == "CIRCLE", (node, v)


def test_dead_leader_puts_every_vehicle_in_failsafe(tmp_path: Path) -> None:
    flight, pids = _fly_with_fault(tmp_path, "leader", signal.SIGKILL)
    _assert_everything_written(flight, pids)
    s = flight.summary
    assert s is not None and flight.exit_code == 1
    lost = s["lost"][0]
    # seen by the launcher (killed by SIGKILL) or by its vehicle (link refused), first wins
    assert lost["process"] == "leader process"
    assert "SIGKILL" in lost["reason"] or "refused" in lost["reason"]
    _assert_failsafe_after_leader_loss(s, lost["t_s"])
    assert "leader process lost" in flight.reason


def test_hung_leader_lockstep_is_seen_within_a_bounded_wait(tmp_path: Path) -> None:
    flight, pids = _fly_with_fault(tmp_path, "leader", signal.SIGSTOP)
    _assert_everything_written(flight, pids)
    s = flight.summary
    assert s is not None and flight.exit_code == 1
    assert "hung" in s["lost"][0]["reason"]
    _assert_failsafe_after_leader_loss(s, s["lost"][0]["t_s"])
    # stopped, it still got SIGCONT + SIGTERM at the end and wrote its counters
    assert s["leader"] is not None


def test_hung_leader_realtime_is_seen_on_simulation_time(tmp_path: Path) -> None:
    flight, pids = _fly_with_fault(tmp_path, "leader", signal.SIGSTOP, clock="realtime",
                                   speedup=2.0)
    _assert_everything_written(flight, pids)
    s = flight.summary
    assert s is not None and flight.exit_code == 1
    lost = s["lost"][0]
    found = re.search(r"silent for ([0-9.]+) s of simulation time", lost["reason"])
    assert found and lost["process"] == "leader process", lost
    silent_s = float(found.group(1))
    assert 2.0 <= silent_s < 4.0  # HANG_SIM_S, and HANG_MIN_WALL_S at x2
    # loitering in circles, the swarm may break up (the judge's comm_failure) before the
    # run's end; until then, every vehicle loiters. A relayed setpoint may reach its
    # follower a little after the leader's last word (wall time on a loaded machine).
    _assert_failsafe_after_leader_loss(s, lost["t_s"] - silent_s,
                                       loiters=s["flight_outcome"] == "running",
                                       transit_s=STEP_S)


def test_dead_radio_ends_the_run_with_a_summary_that_says_so(tmp_path: Path) -> None:
    flight, pids = _fly_with_fault(tmp_path, "radio", signal.SIGKILL, clock="realtime",
                                   speedup=3.0)
    _assert_everything_written(flight, pids)
    assert not flight.result.ok and flight.result.failed == "radio"
    assert flight.exit_code == 1
    assert flight.reason is not None and flight.reason.startswith("radio (pid ")
    assert flight.reason.endswith("died: killed by SIGKILL")
    assert flight.summary is not None and flight.summary["outcome"] == "radio_lost"
    # every vehicle was stopped with SIGTERM and flushed its tlog
    assert set(_heartbeats(flight.tlog_path)) == {1, 2, 3, 4, 5, 6}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_run_and_writes_everything(tmp_path: Path, sig: signal.Signals
                                                     ) -> None:
    env = dict(os.environ, SWARM_KEY_FILE=str(tmp_path / "key"))
    proc = subprocess.Popen(
        [sys.executable, "-m", "leader_brain.cli", "sitl", "--clock", "realtime",
         "--speedup", "2", "--duration", "60", "--controller", "slot", "--gcs", GCS,
         "--log-dir", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=env)
    deadline = time.monotonic() + 60
    tlog = tmp_path / "vehicle1.tlog"
    while time.monotonic() < deadline and not (tlog.exists() and tlog.stat().st_size > 3000):
        time.sleep(0.1)
    with open(f"/proc/{proc.pid}/task/{proc.pid}/children") as fh:
        children = [int(p) for p in fh.read().split()]
    assert len(children) == 9  # radio, six vehicles, leader, ground-station router
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig
    assert err.strip().splitlines()[-1].startswith(f"swarm sitl: interrupted by {sig.name} at t=")
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["outcome"] == "interrupted" and s["vehicles_reporting"] == 6
    beats = _heartbeats(tmp_path / "run.tlog")
    assert all(beats[sysid] >= int(s["end_t_s"]) - 1 for sysid in range(1, 7)), (beats, s)
    assert all(_gone(pid) for pid in children)


def test_the_judge_leaves_a_lost_uav_out() -> None:
    """A lost UAV (frozen where it was) neither disconnects nor collides with the others."""
    sc = load_scenario("keep")
    states = np.zeros((1, 6, 6))
    states[0, :, 0] = [0.0, 20.0, 40.0, -20.0, -40.0, 500.0]  # node 5 far away
    states[0, 3, 1] = 0.0
    states[0, :, 4] = 15.0
    target = np.array([[0.0, 900.0, 40.0]])
    obstacle = np.zeros((1, 3))
    args = (target, obstacle, sc.comm.d_com_m, sc.comm.d_cra_m)
    assert judge_states(states, *args).comm_failure[0]
    alive = np.array([[True] * 5 + [False]])
    assert not judge_states(states, *args, alive=alive).comm_failure[0]
    states[0, 5, 0] = 0.5  # a lost UAV frozen on the leader: no collision
    assert judge_states(states, *args).collision[0]
    assert not judge_states(states, *args, alive=alive).collision[0]


def test_a_follower_dead_at_start_up_is_dropped_too(tmp_path: Path) -> None:
    """Killed before the radio is even listening: the launcher's report is repeated until
    the radio takes it, instead of the radio waiting a minute for a HELLO."""
    pids: dict[str, int] = {}

    def kill_at_once(launcher: Launcher) -> None:
        if not pids:
            pids.update({c.name: c.pid for c in launcher.children})
            os.kill(pids["vehicle 3"], signal.SIGKILL)

    spec = FlightSpec(scenario=load_scenario("keep"), seed=0, controller="slot", gcs_url=GCS,
                      log_dir=tmp_path, duration_s=10.0)
    started = time.monotonic()
    flight = fly(spec, on_tick=kill_at_once)
    assert time.monotonic() - started < 40
    _assert_everything_written(flight, pids)
    s = flight.summary
    assert s is not None and s["outcome"] == "vehicle_lost" and s["lost_vehicles"] == [3]
    assert s["steps"] == 20 and s["vehicles_reporting"] == 5
