"""A decentralized policy in SITL: each follower's actor in its own vehicle process, on what
its own radio delivered, the leader's in the leader process; flown in lockstep against the
env's multi-agent batch on the same seeds, alone and as a residual on each UAV's own slot
command."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from follower_firmware.dec_pilot import AGE_UNHEARD, DecPilot, table_entries, table_message
from follower_firmware.link import AIR_LINK, MavCodec, Signing
from follower_firmware.messages import (
    LEADER_COMPID,
    VEHICLE_COMPID,
    AirPacket,
    pack_air,
    state_message,
)
from leader_brain.learning.dec_policy_file import save_dec_policy
from leader_brain.learning.mappo import DecActor
from leader_brain.sitl.parity import fly_vs_env
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.scenario import firmware_params
from swarm_sitl.processes.dec_host import local_task

SEEDS = (3, 4)
"""a few seeds in CI; ``tools/sitl_parity.py`` flies ten"""
DEC_RESIDUAL = Path(__file__).parent / "data" / "dec-residual-policy"
"""``swarm train --algo ppo-exp-dec --residual slot --steps 8192 --seed 1``"""


def dec_policy_dir(root: Path, seed: int = 0) -> Path:
    """A dec policy (one shared actor) with seeded random weights."""
    torch.manual_seed(seed)
    actor = DecActor(True, (16, 16), -1.0)
    return save_dec_policy(root / "dec", actor, (1.5, 0.5),
                           {"algo": "ppo-exp-dec", "task": "keep", "comm_variant": "protocol"})


@pytest.fixture(scope="module", params=["alone", "residual"])
def dec_flights(request: pytest.FixtureRequest,
                tmp_path_factory: pytest.TempPathFactory) -> list[dict]:
    """Flights of a random actor flying alone, and of a trained residual one on its slot
    commands (each follower's computed in its vehicle, the leader's in the leader process)."""
    root = tmp_path_factory.mktemp("dec")
    policy = dec_policy_dir(root) if request.param == "alone" else DEC_RESIDUAL
    return [fly_vs_env(policy, load_scenario("keep"), s, root / f"seed{s}") for s in SEEDS]


def test_dec_policy_flies_each_actor_where_it_would_fly(dec_flights: list[dict]) -> None:
    """Every follower decided on board every step, on the leader's table its radio
    delivered; the leader process decided for the leader alone and set no follower's."""
    for r in dec_flights:
        s = r["summary"]
        steps = r["sitl_steps"]
        assert s["leader"]["decisions"] == steps
        for node in ("1", "2", "3", "4", "5"):
            v = s["vehicles"][node]
            assert v["dec_decisions"] == steps, node
            assert v["dec_tables"] == steps and v["dec_bad_tables"] == 0, node
            assert v["setpoints_applied"] == steps  # its own actor's, one per step
        assert "dec_decisions" not in s["vehicles"]["0"]
        assert r["hosts"] == 6


def test_dec_policy_in_sitl_matches_the_env(dec_flights: list[dict]) -> None:
    """Same outcome and steps as the env's multi-agent batch on each seed; positions within
    1 mm (float32 on the wire is the only difference)."""
    for r in dec_flights:
        assert r["sitl_outcome"] == r["env_outcome"], r["seed"]
        assert r["sitl_steps"] == r["env_steps"] >= 5, r["seed"]
        assert r["max_position_gap_m"] < 1e-3, r["seed"]


def _pilot(tmp_path: Path, index: int) -> DecPilot:
    from follower_firmware.dec_actor import load_dec_policy

    sc = load_scenario("keep")
    start = np.zeros((6, 6))
    start[:, 0] = np.arange(6) * 10.0
    start[:, 4] = 15.0
    return DecPilot(index, load_dec_policy(dec_policy_dir(tmp_path)), local_task(sc),
                    firmware_params(sc), (np.array([300.0, 0, 40]), np.zeros(3), 0.0),
                    start, 1.0)


def test_pilot_takes_first_hand_states_only(tmp_path: Path) -> None:
    """A neighbour's own uplink is taken, whoever it is addressed to; the same state relayed
    by another UAV is not first hand."""
    pilot = _pilot(tmp_path, 2)
    state = np.array([5.0, 6.0, 0.1, 0.0, 15.0, 0.0])
    frame = MavCodec(5, VEHICLE_COMPID).encode(state_message(state, 2.0, 100.0))
    pilot.hear_air(pack_air(AirPacket(0, 0, 1, frame)), sender=0)  # relayed by node 0
    assert pilot.stamp_s[4] == 1.0
    pilot.hear_air(pack_air(AirPacket(4, 0, 1, frame)), sender=4)  # to its parent, overheard
    assert pilot.stamp_s[4] == 2.0
    np.testing.assert_allclose(pilot.known[4], state, atol=1e-5)


def _pilot_signed(tmp_path: Path, signing: Signing) -> DecPilot:
    pilot = _pilot(tmp_path, 2)
    return DecPilot(2, pilot.actor, pilot.task, pilot.params,
                    (pilot.target[0], pilot.obstacle[0], 0.0), pilot.known, 1.0, signing)


def test_pilot_takes_a_signed_state_only_where_it_can_check_it(tmp_path: Path) -> None:
    """One swarm key: a neighbour's signed uplink is taken. A key per link: this follower
    holds its own key only, so another follower's state cannot be checked and is left out."""
    swarm, own, other = (bytes([n]) * 32 for n in (1, 3, 5))
    state = np.array([5.0, 6.0, 0.1, 0.0, 15.0, 0.0])
    for key, mine, taken in ((swarm, Signing(swarm, AIR_LINK), True),
                             (other, Signing(own, AIR_LINK, peers={(1, LEADER_COMPID): own},
                                             ground=swarm), False)):
        frame = MavCodec(5, VEHICLE_COMPID, signing=Signing(key, AIR_LINK)).encode(
            state_message(state, 2.0, 100.0))
        pilot = _pilot_signed(tmp_path, mine)
        pilot.hear_air(pack_air(AirPacket(4, 0, 1, frame)), sender=4)
        assert bool(pilot.stamp_s[4] == 2.0) == taken
        assert pilot.heard_states == int(taken)


def test_table_entries_fresher_than_held_replace_them(tmp_path: Path) -> None:
    pilot = _pilot(tmp_path, 3)
    states = np.arange(36, dtype=float).reshape(6, 6)
    ages = np.array([0, 0, 2, 0, AGE_UNHEARD, 0])  # entry 2 is from t = 2.0 s: older than held
    pilot.stamp_s[2] = 2.5
    msg = table_message(4, states, ages)
    codec = MavCodec(1, LEADER_COMPID)
    got = codec.parse(codec.encode(msg))[0]
    assert [j for j, _, _ in table_entries(got, 3)] == [0, 1, 2, 4, 5]
    assert table_entries(got, 2) is None  # for another UAV
    pilot.take_table(got, 3.0)
    assert pilot.tables == 1
    np.testing.assert_array_equal(pilot.known[0], states[0])
    assert pilot.stamp_s[0] == 3.0 and pilot.stamp_s[2] == 2.5
    assert pilot.stamp_s[4] == 1.0  # unheard by the leader: the start state is kept


def test_followers_runtime_imports_no_torch() -> None:
    code = ("import sys, swarm_sitl.processes.vehicle, follower_firmware.dec_pilot, "
            "follower_firmware.dec_actor; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'leader_brain'));"
            "print(bad); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr


def test_per_host_times_are_written(dec_flights: list[dict]) -> None:
    """All decisions summed over six hosts cost more than the slowest host's per step."""
    r = dec_flights[0]
    assert r["all_decisions_ms"] > r["latency_ms"] > 0
    assert r["all_decisions_ms"] > r["inference_ms"] > 0


def test_a_dec_residual_policy_flies_on_its_slot_commands_in_sitl_too(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The residual policy's env rollout is not the same actor's alone (so the SITL flights
    that match it fly the slot commands), and swarm sitl refuses it in one line where a UAV
    cannot compute its slot command (the change task's merge plan is the leader's)."""
    from follower_firmware.dec_actor import load_dec_policy
    from leader_brain.cli import main
    from leader_brain.sitl.parity import env_rollout

    alone = tmp_path / "alone"
    alone.mkdir()
    meta = load_dec_policy(DEC_RESIDUAL).meta
    (alone / "policy.json").write_text(json.dumps(
        {k: v for k, v in meta.items() if not k.startswith("residual")}))
    (alone / "weights.npz").write_bytes((DEC_RESIDUAL / "weights.npz").read_bytes())
    sc = load_scenario("keep")
    with_slot, outcome = env_rollout(DEC_RESIDUAL, sc, SEEDS[0])
    without, _ = env_rollout(alone, sc, SEEDS[0])
    assert outcome == "success"
    n = min(len(with_slot), len(without))
    assert np.abs(with_slot[:n, :, :2] - without[:n, :, :2]).max() > 1.0
    assert main(["sitl", "--policy", str(DEC_RESIDUAL), "--task", "change", "--force",
                 "--seed", "0"]) == 2
    err = capsys.readouterr().err
    assert "column merge moves every slot" in err and len(err.strip().splitlines()) == 1, err
