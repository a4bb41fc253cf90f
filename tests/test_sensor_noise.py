"""Sensor noise (``[sensor]``): the followers' reported states carry measurement errors, apart
from the air; seeded by the reset seed; the same in the env and in a SITL flight."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from env_rollout import env_rollout

from leader_brain.learning.core import FormationCore
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model import sensor
from swarm_sitl.model.config import TASKS, ConfigError, load_scenario

NOISY = ("sensor.pos_sigma_m=0.8", "sensor.heading_sigma_rad=0.02",
         "sensor.speed_sigma_mps=0.3")
STEPS = 6


@pytest.mark.parametrize("task", TASKS)
def test_shipped_scenarios_have_no_sensor_noise(task: str) -> None:
    """Today's flights do not change: the leader hears the true states."""
    cfg = load_scenario(task).sensor
    assert (cfg.pos_sigma_m, cfg.heading_sigma_rad, cfg.speed_sigma_mps) == (0.0, 0.0, 0.0)
    assert not cfg.enabled


def test_a_negative_or_bad_sigma_is_refused_naming_the_field() -> None:
    with pytest.raises(ConfigError, match=r"^sensor\.pos_sigma_m: must be"):
        load_scenario("keep", ["sensor.pos_sigma_m=-1"])
    with pytest.raises(ConfigError, match=r"sensor\.bogus'?: unknown key"):
        load_scenario("keep", ["sensor.bogus=1"])


def test_measured_errors_have_the_configured_size_on_the_measured_fields_only() -> None:
    cfg = sensor.SensorConfig(pos_sigma_m=2.0, heading_sigma_rad=0.1, speed_sigma_mps=0.5)
    state = np.tile([10.0, -5.0, 3.1, 0.2, 15.0, 0.05], (20000, 1))
    z = np.random.default_rng(3).standard_normal((20000, sensor.ERROR_DIM))
    out = sensor.measured(state, z, cfg)
    err = out - state
    err[:, 2] = np.angle(np.exp(1j * err[:, 2]))
    np.testing.assert_allclose(err[:, [0, 1, 2, 4]].std(axis=0), [2.0, 2.0, 0.1, 0.5],
                               rtol=0.03)
    assert np.array_equal(out[:, [3, 5]], state[:, [3, 5]])  # roll and roll rate as flown
    assert (out[:, 2] >= -np.pi).all() and (out[:, 2] < np.pi).all()  # wrapped
    assert np.array_equal(state[:, 0], np.full(20000, 10.0))  # pure: the input is untouched


def _fly_env(overrides: tuple[str, ...], seed: int, num_envs: int = 3
             ) -> tuple[np.ndarray, np.ndarray]:
    """(true states, the leader's delivered followers) ``(STEPS, N, ...)`` under zero
    actions, which do not depend on what the leader sees."""
    core = FormationCore(load_scenario("keep", list(overrides)), num_envs)
    core.reset(seed=seed)
    states, delivered = [], []
    for _ in range(STEPS):
        core.step(np.zeros((num_envs, 6, 2)))
        states.append(core.state.copy())
        delivered.append(core.delivered.copy())
    return np.asarray(states), np.asarray(delivered)


@pytest.mark.parametrize("radio", [(), ("comm.loss_prob=0.1", "comm.latency_s=0.1")])
def test_the_env_reports_measured_states_seeded_and_apart_from_the_air(radio: tuple) -> None:
    true_quiet, seen_quiet = _fly_env(radio, seed=7)
    true, seen = _fly_env((*radio, *NOISY), seed=7)
    # The air and the radio draw on their own streams: the first step, flown before any
    # report, is the one without sensor noise (later the setpoints' targets, computed from
    # the leader's measured view, steer the followers, as a firmware's do; without a lossy
    # radio the quiet env flies the actions themselves, the same to rounding).
    np.testing.assert_allclose(true[0], true_quiet[0], rtol=0, atol=1e-9)
    assert not np.array_equal(true, true_quiet)
    # The leader's view is the true reports with the errors on x, y, heading, speed.
    assert not np.array_equal(seen, seen_quiet)
    diff = seen - seen_quiet
    assert (np.abs(diff[..., [0, 1, 4]]) > 0).mean() > 0.5
    assert np.array_equal(diff[..., [3, 5]], np.zeros_like(diff[..., [3, 5]]))
    # Seeded from reset(seed=): the same seed gives the same errors, another seed others.
    assert np.array_equal(_fly_env((*radio, *NOISY), seed=7)[1], seen)
    assert not np.array_equal(_fly_env((*radio, *NOISY), seed=8)[1], seen)


def test_without_sensor_noise_the_leader_hears_the_true_states() -> None:
    true, seen = _fly_env((), seed=7)
    assert np.array_equal(seen, true[:, :, 1:])


@pytest.mark.parametrize("node", [1, 3, 5])
def test_a_sitl_follower_measures_its_state_with_the_envs_errors(node: int) -> None:
    """The vehicle process's sensor (one episode, its own row) gives exactly the report the
    env's leader takes for that follower at every step."""
    seed = 11
    true, seen = _fly_env(NOISY, seed=seed, num_envs=1)
    mine = sensor.FollowerSensor(load_scenario("keep", list(NOISY)).sensor, seed, node)
    for k in range(STEPS):
        mine.draw()
        assert np.array_equal(mine.measure(true[k, 0, node]), seen[k, 0, node - 1])


def test_a_lockstep_sitl_flight_with_sensor_noise_is_the_envs(tmp_path: Path) -> None:
    """The followers' reports in SITL carry the env's errors: slot, steering on them, flies
    the env's flight (it flies another without the errors)."""
    seed = 3
    env, outcome = env_rollout(seed, NOISY)
    quiet, _ = env_rollout(seed)
    n = min(len(env), len(quiet))
    assert np.abs(env[:n, :, :2] - quiet[:n, :, :2]).max() > 0.05  # the errors steer
    spec = FlightSpec(scenario=load_scenario("keep", list(NOISY)), seed=seed,
                      controller="slot", gcs_url="udpout:127.0.0.1:9", log_dir=tmp_path)
    flight = fly(spec)
    assert flight.result.ok, flight.result.message
    sitl = np.load(flight.tracks_path)
    assert flight.summary["outcome"] == outcome
    assert sitl.shape == env.shape
    # float32 on the MAVLink wire is the only difference (as without sensor noise)
    assert np.abs(sitl[..., :2] - env[..., :2]).max() < 1e-3
    assert np.abs(np.angle(np.exp(1j * (sitl[..., 2] - env[..., 2])))).max() < 1e-4
