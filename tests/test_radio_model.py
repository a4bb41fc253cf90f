"""The radio model shared by the env and the SITL radio: its statistics, how the env and the
SITL medium agree on them, and that the firmware and the leader cope with what it does."""

from __future__ import annotations

import numpy as np
import pytest

from follower_firmware.kinematics import FlightLimits
from follower_firmware.messages import AirPacket, encode_setpoint, pack_air
from follower_firmware.node import FirmwareNode
from follower_firmware.params import FirmwareParams, Home
from follower_firmware.swarm import NUM_UAVS
from leader_brain.bridge import mission_from_scenario
from leader_brain.learning.core import FormationCore
from leader_brain.learning.delivery import Paths, RadioDelivery
from leader_brain.runtime.brain import LeaderBrain
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.view import Limits, predict
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model import radio_model
from swarm_sitl.model.config import ConfigError, load_scenario
from swarm_sitl.model.dynamics import ModelParams, step
from swarm_sitl.model.radio_model import RadioParams
from swarm_sitl.processes.medium import Medium

GE = RadioParams(loss_model="gilbert_elliott", ge_good_loss_prob=0.0, ge_bad_loss_prob=1.0,
                 ge_good_mean_s=4.5, ge_bad_mean_s=0.5)
"""10 % mean loss in bursts of half a second on average"""
PACKET_S = 0.1


def loss_runs(lost: np.ndarray) -> np.ndarray:
    """Lengths of the runs of consecutive losses."""
    edges = np.diff(np.concatenate([[0], lost.astype(int), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


def medium_series(p: RadioParams, packets: int, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(lost, delay) of ``packets`` transmissions 0 -> 1 through the SITL medium."""
    medium = Medium(30.0, p, seed)
    packet = pack_air(AirPacket(0, 1, 0, b"x"))
    lost, delay = np.zeros(packets, bool), np.full(packets, np.nan)
    for k in range(packets):
        heard = [d for n, d, _ in medium.transmit(0, [packet], [1], k * PACKET_S) if n == 1]
        lost[k] = not heard
        if heard:
            delay[k] = heard[0]
    return lost, delay


def test_gilbert_elliott_losses_come_in_bursts() -> None:
    ge_lost, _ = medium_series(GE, 20000)
    ber_lost, _ = medium_series(RadioParams(loss_prob=radio_model.mean_loss_prob(GE)), 20000)
    assert radio_model.mean_loss_prob(GE) == pytest.approx(0.1)
    assert ge_lost.mean() == pytest.approx(0.1, abs=0.03)
    assert ber_lost.mean() == pytest.approx(0.1, abs=0.01)
    # Bernoulli's runs average 1 / (1 - p) ~ 1.1 packets; half-second bursts, ~5 packets.
    assert loss_runs(ber_lost).mean() < 1.3
    assert loss_runs(ge_lost).mean() > 3.0


def test_delay_is_latency_plus_bounded_jitter() -> None:
    p = RadioParams(latency_s=0.1, jitter_s=0.02)
    _, delay = medium_series(p, 4000)
    assert delay.min() >= 0.08 and delay.max() <= 0.12
    assert delay.mean() == pytest.approx(0.1, abs=0.002)
    assert delay.std() == pytest.approx(0.04 / np.sqrt(12), rel=0.1)


def one_hop_env(p: RadioParams, envs: int) -> tuple[np.ndarray, np.ndarray]:
    """(delivered, delay) of one state per follower, each one hop from the leader."""
    air = RadioDelivery(p, envs, 0.5, 5)
    parents = np.zeros((envs, NUM_UAVS), dtype=np.int64)
    paths = Paths(parents, np.ones((envs, NUM_UAVS - 1), bool),
                  np.ones((envs, NUM_UAVS - 1), dtype=np.int64))
    bad = air.links_at(np.random.default_rng(1), np.zeros(envs))
    return air._hops(np.random.default_rng(2), paths, bad, upward=True)


@pytest.mark.parametrize("p", [RadioParams(loss_prob=0.2, latency_s=0.1, jitter_s=0.02),
                               GE], ids=["bernoulli", "gilbert_elliott"])
def test_env_and_sitl_medium_agree(p: RadioParams) -> None:
    sitl_lost, sitl_delay = medium_series(p, 4000)
    ok, env_delay = one_hop_env(p, 2000)
    assert ok.mean() == pytest.approx(1 - sitl_lost.mean(), abs=0.03)
    assert ok.mean() == pytest.approx(1 - radio_model.mean_loss_prob(p), abs=0.03)
    got = env_delay[ok]
    for q in (0.1, 0.5, 0.9):
        assert np.quantile(got, q) == pytest.approx(np.nanquantile(sitl_delay, q), abs=0.003)


def test_duplicates_arrive_later_and_are_counted() -> None:
    medium = Medium(30.0, RadioParams(latency_s=0.05, duplicate_prob=0.5), 1)
    packet = pack_air(AirPacket(0, 1, 0, b"x"))
    copies = [medium.transmit(0, [packet], [1], 0.0) for _ in range(400)]
    twice = [c for c in copies if len(c) == 2]
    assert 150 < len(twice) < 250 and medium.duplicates == len(twice)
    assert all(c[1][1] == pytest.approx(c[0][1] + 0.05) for c in twice)


def test_config_refuses_bad_radio_settings() -> None:
    with pytest.raises(ConfigError, match="comm.jitter_s"):
        load_scenario("keep", ["comm.latency_s=0.05", "comm.jitter_s=0.1"])
    with pytest.raises(ConfigError, match="comm.loss_model"):
        load_scenario("keep", ["comm.loss_model='burst'"])
    with pytest.raises(ConfigError, match="comm.loss_prob"):
        load_scenario("keep", ["comm.loss_model='gilbert_elliott'", "comm.loss_prob=0.1"])
    with pytest.raises(ConfigError, match="comm.ge_bad_mean_s"):
        load_scenario("keep", ["comm.ge_bad_mean_s=0"])


def follower(sysid: int = 2) -> FirmwareNode:
    limits = FlightLimits(a_v_max_mps2=1.5, alpha_phi_max_radps2=0.5, w_max_radps=0.35,
                          phi_max_rad=0.6)
    p = FirmwareParams.for_swarm(limits=limits, d_com_m=30, dt_s=0.5, v_cruise_mps=15,
                                 substep_s=0.1)
    return FirmwareNode(sysid, p, Home())


def test_a_late_or_repeated_setpoint_never_replaces_a_newer_one() -> None:
    node = follower()
    params = node.params
    state = np.array([0.0, 0.0, 1.57, 0.0, 15.0, 0.0])
    node.update(0.0, state)
    newer = encode_setpoint(2, 1.0, 0.2, 0.0, params, seq=1, time_boot_ms=1500)
    older = encode_setpoint(2, -1.0, -0.2, 0.0, params, seq=2, time_boot_ms=1000)
    node.receive_companion(newer, 1.6)
    node.receive_companion(older, 1.7)  # reordered by the radio
    node.receive_companion(newer, 1.8)  # duplicated by the radio
    # the newer one steers to its roll-rate target (0 + 0.2 * 0.5) in the 0.2 s it has left
    assert node.update(1.9, state).command == pytest.approx((1.0, 0.5))
    assert node.counters.setpoints_applied == 1
    assert node.counters.stale_setpoints == 1 and node.counters.duplicate_setpoints == 1
    # the duplicate did not stretch the hold: half a period after the first copy it is over
    a_v, alpha = node.update(2.15, state).command
    assert (a_v, alpha) == pytest.approx((0.0, 0.0))


def test_the_leader_keeps_the_newest_state() -> None:
    sc = load_scenario("keep")
    mission = mission_from_scenario(sc)
    brain = LeaderBrain(mission, (0, 400, 40), (0, 0, 0), 1.57,
                        make_controller("slot", mission))
    own = np.array([0.0, 0.0, 1.57, 0.0, 15.0, 0.0])
    brain.on_state(1, own, 2.0)
    new, old = own + [10, 0, 0, 0, 0, 0], own + [-10, 0, 0, 0, 0, 0]
    brain.on_state(2, new, 1.5)
    brain.on_state(2, old, 1.0)
    brain.on_state(2, new, 1.5)
    assert brain.stamp_s[1] == 1.5 and brain.states[1, 0] == 10.0


def test_prediction_flies_the_sent_setpoints() -> None:
    sc = load_scenario("keep")
    lim = Limits.of(mission_from_scenario(sc))
    params = ModelParams.from_config(sc.model)
    start = np.tile([200.0, 0.0, 1.2, 0.1, 15.0, 0.05], (1, 5, 1))
    cmd = np.tile([0.8, -0.3], (1, 1, 5, 1))
    truth = step(start.copy(), cmd[:, 0], np.zeros((1, 5, 4)), params)
    targets = lim.targets(start[:, None], cmd)
    guess = predict(start, np.zeros((1, 5)), np.array([0.5]), targets, np.zeros((1, 1)), lim)
    assert np.abs(guess - truth).max() < 1e-9
    same = predict(start, np.full((1, 5), 0.5), np.array([0.5]), targets, np.zeros((1, 1)),
                   lim)
    assert np.array_equal(same, start)


def run_env(sets: list[str], seed: int) -> tuple[np.ndarray, np.ndarray]:
    sc = load_scenario("keep", sets)
    core = FormationCore(sc, 16)
    core.reset(seed=seed)
    ctl = make_controller("slot", core.mission)
    for _ in range(40):
        core.step(ctl(core.view()))
    return core.state, core.age_s


def test_env_with_a_slow_lossy_radio_is_deterministic_per_seed() -> None:
    sets = ["comm.loss_prob=0.1", "comm.latency_s=0.1", "comm.jitter_s=0.02",
            "comm.duplicate_prob=0.1"]
    a, b, c = run_env(sets, 5), run_env(sets, 5), run_env(sets, 6)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    # with latency, states are reported ahead of the decision and arrive late
    assert np.all(a[1] >= radio_model.report_lead_s(
        load_scenario("keep", sets).comm.radio, 0.5, 5) - 1e-9)


@pytest.mark.slow
def test_lockstep_with_a_slow_lossy_radio_is_deterministic_per_seed(tmp_path) -> None:
    sc = load_scenario("keep", ["comm.loss_prob=0.1", "comm.latency_s=0.1",
                                "comm.jitter_s=0.02", "comm.duplicate_prob=0.1"])
    flights = []
    for run in ("a", "b"):
        spec = FlightSpec(scenario=sc, seed=4, controller="slot", duration_s=6.0,
                          gcs_url="udpout:127.0.0.1:9", log_dir=tmp_path / run)
        flight = fly(spec)
        assert flight.result.ok, flight.result.message
        flights.append(flight)
    a, b = flights
    assert np.array_equal(np.load(a.tracks_path), np.load(b.tracks_path))
    # what the radio and the firmware did; not what other processes on the machine sent
    host = ("sim_bad_datagrams", "sim_foreign_datagrams", "bad_packets", "gcs_errors",
            "bad_datagrams", "foreign_datagrams", "companion_errors", "link_oversize")
    for key in ("outcome", "steps", "formation_error_mean_m", "transmissions"):
        assert a.summary[key] == b.summary[key], key
    assert ({k: v for k, v in a.summary["radio"].items() if k not in host}
            == {k: v for k, v in b.summary["radio"].items() if k not in host})
    for node, counts in a.summary["vehicles"].items():
        assert ({k: v for k, v in counts.items() if k not in host}
                == {k: v for k, v in b.summary["vehicles"][node].items() if k not in host})
    radio = a.summary["radio"]
    assert radio["latency_s"] == 0.1 and radio["losses"] > 0 and radio["duplicates"] > 0
    vehicles = a.summary["vehicles"].values()
    assert all(v["setpoints_applied"] > 0 for v in vehicles)
