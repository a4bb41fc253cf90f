"""``swarm fly``: start-up checks against fake peers on 127.0.0.1 UDP, and the dry run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fake_peers import Peer, swarm

from follower_firmware.keys import new_key
from follower_firmware.link import COMPANION_LINK, MavCodec, mavlink
from leader_brain.runtime.policy import shipped_policy_dir
from swarm_sitl.processes.launcher import free_udp_ports


@pytest.fixture()
def setup(tmp_path: Path) -> tuple[Path, bytes, Path, int]:
    key_file = tmp_path / "swarm.key"
    key = new_key(key_file)
    plan = tmp_path / "plan.json"
    subprocess.run([sys.executable, "-m", "leader_brain.cli", "fly", "--write-plan", str(plan)],
                   check=True, capture_output=True, timeout=120)
    return key_file, key, plan, free_udp_ports(1)[0]


def fly(key_file: Path, plan: Path, port: int, *extra: str,
        timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "leader_brain.cli", "fly", "--plan", str(plan), "--link",
            f"udpin:127.0.0.1:{port}", "--key-file", str(key_file), "--silent-s", "1",
            "--heard-s", "1.5", "--listen-s", "1", *extra]
    if "--controller" not in extra and "--policy" not in extra:
        argv += ["--controller", "slot"]
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s)


def _one_line_failure(res: subprocess.CompletedProcess[str], needle: str) -> None:
    assert res.returncode == 2, res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarm fly: error: "), res.stderr
    assert needle in lines[0], lines[0]


def test_a_silent_link_fails_in_one_line(setup: tuple[Path, bytes, Path, int]) -> None:
    key_file, _, plan, port = setup
    _one_line_failure(fly(key_file, plan, port), "is silent: nothing received in 1 s")


def test_missing_sysids_are_named(setup: tuple[Path, bytes, Path, int]) -> None:
    key_file, key, plan, port = setup
    with swarm([Peer(i, key) for i in (1, 2, 3)], port):
        res = fly(key_file, plan, port)
    _one_line_failure(res, "no heartbeat or state from sysid 4, 5, 6 within 1.5 s")


def test_a_missing_sysid_not_expected_is_fine(setup: tuple[Path, bytes, Path, int]) -> None:
    key_file, key, plan, port = setup
    # the leader UAV's own companion firmware may also be (1, 191), on another signing link
    with swarm([Peer(i, key) for i in (1, 2, 3)] + [Peer(1, key, compid=191)], port):
        res = fly(key_file, plan, port, "--expect", "1-3", "--dry-run", "--decisions", "1")
    assert res.returncode == 0, res.stderr
    assert "heard sysids [1, 2, 3]" in res.stdout


@pytest.mark.parametrize(("bad", "needle"), [
    ("clash", "sysid 3 component 1: its frames' sequence numbers interleave"),
    ("types", "sysid 3 component 1 announces two vehicle types"),
    ("leader", "another component 191 of system 1 is on the link"),
    ("unsigned", "sysid 4 sends unsigned frames"),
    ("wrong_key", "sysid 5 signs with another key"),
])
def test_bad_peers_stop_the_leader_in_one_line(setup: tuple[Path, bytes, Path, int], bad: str,
                                               needle: str) -> None:
    key_file, key, plan, port = setup
    peers = [Peer(i, key) for i in range(1, 7)]
    if bad == "clash":
        peers.append(Peer(3, key))
    elif bad == "types":
        peers.append(Peer(3, key, mav_type=mavlink.MAV_TYPE_QUADROTOR))
    elif bad == "leader":
        peers.append(Peer(1, key, compid=191, link_id=COMPANION_LINK))
    elif bad == "unsigned":
        peers[3] = Peer(4, None)
    else:
        peers[4] = Peer(5, bytes(range(32)))
    with swarm(peers, port):
        res = fly(key_file, plan, port)
    _one_line_failure(res, needle)


def test_a_policy_for_another_task_is_refused_before_the_link(
        setup: tuple[Path, bytes, Path, int]) -> None:
    key_file, _, plan, port = setup
    res = fly(key_file, plan, port, "--policy", str(shipped_policy_dir("obstacle")))
    _one_line_failure(res, "trained for task 'obstacle'")


def _shipped_hash() -> str:
    """The shipped keep policy's config hash, as its policy.json records it."""
    return str(json.loads((shipped_policy_dir("keep") / "policy.json").read_text())["config_hash"])


def test_a_policy_with_another_config_hash_is_refused(setup: tuple[Path, bytes, Path, int]
                                                      ) -> None:
    key_file, _, plan, port = setup
    res = fly(key_file, plan, port, "--policy", "default", "--config-hash", "feedfeedfeedfeed")
    _one_line_failure(res, f"its config hash is '{_shipped_hash()}', not 'feedfeedfeedfeed'")


@pytest.mark.parametrize("fmt", ["npz", "onnx"])
def test_dry_run_prints_the_setpoints_and_sends_none(setup: tuple[Path, bytes, Path, int],
                                                     tmp_path: Path, fmt: str) -> None:
    key_file, key, plan, port = setup
    policy = str(shipped_policy_dir("keep"))
    if fmt == "onnx":
        policy = str(tmp_path / "keep.onnx")
        subprocess.run([sys.executable, "-m", "leader_brain.cli", "export",
                        str(shipped_policy_dir("keep")), "--to", policy, "--no-check"],
                       check=True, capture_output=True, timeout=120)
    with swarm([Peer(i, key) for i in range(1, 7)], port) as peers:
        res = fly(key_file, plan, port, "--policy", policy, "--dry-run", "--decisions", "2")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "heard sysids [1, 2, 3, 4, 5, 6]" in res.stdout and "DRY RUN" in res.stdout
    assert f"(ppo-exp, task keep, config {_shipped_hash()})" in res.stdout
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("dry-run")]
    assert len(lines) == 12  # two decisions, six UAVs
    assert {ln.split("sysid ")[1].split(":")[0] for ln in lines} == {"1", "2", "3", "4", "5", "6"}
    assert all("SET_ATTITUDE_TARGET roll_rate" in ln and "thrust" in ln for ln in lines)
    # what did reach the peers: heartbeats only, no setpoint
    got = {m.get_type() for p in peers for m in MavCodec(255, 0).parse(p.received)}
    assert "HEARTBEAT" in got and "SET_ATTITUDE_TARGET" not in got


@pytest.mark.slow
def test_swarm_fly_as_the_sitl_leader_flies_the_same_flight(tmp_path: Path) -> None:
    from leader_brain.sitl.flight import FlightSpec
    from leader_brain.sitl.flight import fly as sitl_fly
    from swarm_sitl.model.config import load_scenario

    tracks = {}
    for leader in ("process", "fly"):
        spec = FlightSpec(scenario=load_scenario("keep"), seed=3, controller="slot",
                          gcs_url="udpout:127.0.0.1:9", log_dir=tmp_path / leader,
                          key_file=tmp_path / "swarm.key", leader=leader)
        flight = sitl_fly(spec)
        assert flight.result.ok, flight.result.message
        assert flight.summary is not None and flight.summary["outcome"] == "success"
        tracks[leader] = np.load(flight.tracks_path)
    log = (tmp_path / "fly" / "leader.log").read_text()
    assert "heard sysids [1, 2, 3, 4, 5, 6] (signed" in log
    np.testing.assert_array_equal(tracks["fly"], tracks["process"])
