"""A lost relay does not end the flight: the split is recorded, the formation closes up,
and the follower it cut off is fetched back and rejoins in GUIDED (docs/sitl.md)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from leader_brain.bridge import mission_from_scenario
from leader_brain.commands.sitl import parse_kill
from leader_brain.errors import UserError
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.heal import GONE_S, Healer
from leader_brain.runtime.view import LeaderView
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.outcome import Outcome
from swarm_sitl.model.scenario import sitl_episode
from swarm_sitl.processes.summary import FlightJudge

GCS = "udpout:127.0.0.1:9"


def _split_states() -> np.ndarray:
    """Six UAVs flying north; sysid 3 40 m out on the left with no relay between."""
    states = np.zeros((6, 6))
    states[:, 0] = [0.0, -200.0, -40.0, 20.0, 40.0, 0.0]  # sysid 2 lost (far off)
    states[:, 1] = [0.0, 0.0, 0.0, 0.0, 0.0, -18.0]
    states[:, 2] = np.pi / 2
    states[:, 4] = 15.0
    return states


def test_a_split_is_an_event_with_its_spell_recorded_unless_asked_to_end() -> None:
    sc = load_scenario("keep")
    setup = sitl_episode(sc, 0).setup
    alive = np.array([True, False, True, True, True, True])  # sysid 2 (the relay) lost
    env_rule = FlightJudge(sc, setup, end_on_comm_failure=True)
    assert env_rule.observe(_split_states(), alive) == Outcome.COMM_FAILURE
    judge = FlightJudge(sc, setup, end_on_comm_failure=False, t0_s=1.0)
    for _ in range(3):
        assert judge.observe(_split_states(), alive) == Outcome.RUNNING
    back = _split_states()
    back[2, 0] = -20.0  # in range of the leader again
    assert judge.observe(back, alive) == Outcome.RUNNING
    dt = sc.model.dt_s
    assert judge.contact == [{"sysid": 3, "from_t_s": 1.0 + dt, "to_t_s": 1.0 + 4 * dt,
                              "duration_s": 3 * dt}]
    assert judge.comm_failures == 3
    # at the target, but with a follower cut off, is no success; in contact, it is
    judge.target = np.array([0.0, 0.0, 50.0])
    assert judge.observe(_split_states(), alive) == Outcome.RUNNING
    assert judge.observe(back, alive) == Outcome.SUCCESS


def _view(heard_age_s: float) -> LeaderView:
    """The leader's view of :func:`_split_states`, sysid 2 and 3 last heard that long ago."""
    states = _split_states()
    age = np.zeros((1, 5))
    age[0, :2] = heard_age_s
    return LeaderView(states[None, 0], states[None, 1:], age, np.array([np.pi / 2]),
                      np.array([[0.0, 2000.0, 40.0]]), np.zeros((1, 3)), np.zeros((1, 2)))


def test_the_healer_flies_the_pilot_unchanged_while_every_follower_is_heard() -> None:
    mission = mission_from_scenario(load_scenario("keep"))
    slot = make_controller("slot", mission)
    healer = Healer(lambda m: make_controller("slot", m), mission)
    for _ in range(5):
        assert np.array_equal(healer(_view(0.0)), slot(_view(0.0)))


def test_the_healer_closes_the_slots_and_turns_the_leader_to_the_orphan() -> None:
    mission = mission_from_scenario(load_scenario("keep"))
    # slots in the frame of _split_states (reference heading north): sysid 2 and 3 at 20
    # and 40 m west, sysid 4 and 5 east, sysid 6 behind
    mission = dataclasses.replace(mission, slot_bearing_rad=(np.pi / 2,) * 2
                                  + (-np.pi / 2,) * 2 + (np.pi,),
                                  slot_length_m=(20.0, 40.0, 20.0, 40.0, 18.0))
    healer = Healer(lambda m: make_controller("slot", m), mission)
    view = _view(0.0)
    view.followers[0, 0, 0] = -20.0  # sysid 2 in its slot
    healer(view)  # all heard: remembered where they were
    dt = mission.dt_s
    for k in range(1, int(np.ceil(GONE_S / dt)) + 2):  # everyone flies north at 15 m/s
        moved = view._replace(own=view.own.copy(), followers=view.followers.copy(),
                              age_s=np.array([[k * dt] * 2 + [0.0] * 3]))
        moved.own[0, 1] += 15.0 * dt * k
        moved.followers[0, :, 1] += 15.0 * dt * k
        out = healer(moved)
        if k * dt < GONE_S - dt:  # late, not yet gone: no slot is given away
            assert healer._closed_lengths() == mission.slot_length_m
    # sysid 2 would be heard where it must be (20 m from the leader): gone; sysid 3 must be
    # 40 m out, beyond everyone's 30 m: an orphan, fetched
    assert healer.gone == {0} and healer.orphans == {1}
    assert healer._closed_lengths() == (20.0, 20.0, 20.0, 40.0, 18.0)  # 3 moves in
    view = moved
    slot = make_controller("slot", mission)
    assert slot(view)[0, 0, 1] == pytest.approx(0.0, abs=1e-9)  # the target: straight on
    to_the_left = slot(view._replace(target=np.array([[-20.0, 75.0, 10.0]])))[0, 0, 1]
    assert out[0, 0, 1] != 0 and np.sign(out[0, 0, 1]) == np.sign(to_the_left)


def test_kill_takes_sysid_at_seconds_and_names_what_was_written() -> None:
    assert parse_kill("4@15") == (4, 15.0)
    for bad in ("4", "7@1", "x@1", "2@-1", "2@nan"):
        with pytest.raises(UserError, match=f"--kill {bad}"):
            parse_kill(bad)


@pytest.mark.slow
def test_a_lost_relay_heals_and_the_orphan_rejoins_in_guided(tmp_path: Path) -> None:
    """Sysid 2 relays for sysid 3 (40 m from the leader, 30 m range): killed at 15 s, sysid 3
    is cut off, flies its failsafe, is fetched, rejoins in GUIDED and the survivors reach
    the target together. With the env's rule the same flight ends at the split."""
    spec = FlightSpec(scenario=load_scenario("keep"), seed=1, controller="slot", gcs_url=GCS,
                      log_dir=tmp_path / "heal", kill_at=((2, 15.0),))
    s = fly(spec).summary
    assert s is not None
    assert s["lost_vehicles"] == [2] and s["flight_outcome"] == "success", s["reason"]
    gaps = [g for g in s["out_of_contact"] if g["sysid"] == 3]
    assert gaps and all(g["to_t_s"] is not None for g in gaps), gaps
    assert gaps[0]["from_t_s"] == pytest.approx(16.0, abs=1.0)
    fw = s["vehicles"]["2"]  # sysid 3's counters
    assert fw["fbwb_at_ms"] > 16000 and fw["mode"] == "GUIDED"
    assert "follower sysid 3 heard again" in (tmp_path / "heal" / "leader.log").read_text()

    ended = fly(dataclasses.replace(spec, log_dir=tmp_path / "env", end_on="comm_failure"))
    assert ended.summary is not None and ended.summary["flight_outcome"] == "comm_failure"
    assert ended.summary["steps"] < s["steps"]
