"""Wind: the leader estimates its drift from its own track and steers its track at the target."""

from __future__ import annotations

import numpy as np
import pytest

from leader_brain.commands.eval import DEFAULT_EVAL_SEED, controller_act_fn
from leader_brain.learning.core import FormationCore
from leader_brain.learning.evaluate import evaluate
from leader_brain.runtime.controllers import crab_heading, make_controller
from leader_brain.runtime.view import DRIFT_TAU_S, track_drift
from swarm_sitl.model import turbulence
from swarm_sitl.model.config import load_scenario


def test_the_drift_estimate_settles_on_a_steady_wind() -> None:
    sc = load_scenario("keep", ["noise.wind_x_mps=-3", "noise.wind_y_mps=1.5",
                                "noise.sigma_xy_mps=0.5"])
    core = FormationCore(sc, 16)
    core.reset(seed=5)
    ctl = make_controller("slot", core.mission)
    flown = []
    axis = turbulence.mean_wind_axis(core.noise.mean_x_mps, core.noise.mean_y_mps)
    for _ in range(60):
        # The wind the leader flies this step: the steady wind plus its turbulence, whose
        # gusts last longer (L_u / V, about 17 s) than the estimate averages over.
        gx, gy = (g[:, :1] for g in turbulence.uav_gusts(core.gust, axis, core.noise.rho))
        flown.append(np.stack([gx[:, 0], gy[:, 0]], axis=-1) + [-3.0, 1.5])
        core.step(ctl(core.view()))
    recent = np.mean(flown[-round(DRIFT_TAU_S / sc.model.dt_s):], axis=0)
    assert np.abs(core.drift - recent).max() < 0.5
    assert np.abs(core.drift.mean(axis=0) - recent.mean(axis=0)).max() < 0.15
    core.reset(mask=np.arange(16) < 4)
    assert np.all(core.drift[:4] == 0.0) and np.all(core.drift[4:] != 0.0)


def test_drift_is_what_the_track_shows_beyond_the_air_velocity() -> None:
    before = np.array([[0.0, 0.0, 0.0, 0.0, 15.0, 0.0]])
    after = np.array([[7.5, 1.0, 0.0, 0.0, 15.0, 0.0]])  # 0.5 s east at 15 m/s, 2 m/s north
    drift = np.zeros((1, 2))
    for _ in range(200):
        drift = track_drift(drift, before, after, 0.5)
    np.testing.assert_allclose(drift, [[0.0, 2.0]], atol=1e-9)
    # twice the time between samples moves the estimate further, as the same time constant says
    one = track_drift(np.zeros((1, 2)), before, after, 0.5)
    two = track_drift(np.zeros((1, 2)), before, after * [2, 2, 1, 1, 1, 1], 1.0)
    assert two[0, 1] > one[0, 1] > 0.0


@pytest.mark.parametrize("drift", [(0.0, 0.0), (-4.0, 0.0), (3.0, -2.0)])
def test_the_crab_heading_puts_the_ground_track_on_the_target(drift: tuple[float, float]) -> None:
    pos = np.array([[200.0, -400.0]])
    aim = np.array([[260.0, 400.0]])
    w = np.array([drift])
    heading = crab_heading(pos, aim, w, np.array([15.0]))
    ground = 15.0 * np.stack([np.cos(heading), np.sin(heading)], -1) + w
    line = aim - pos
    cross = ground[:, 0] * line[:, 1] - ground[:, 1] * line[:, 0]
    assert abs(cross[0]) < 1e-9 * np.linalg.norm(line) * 15.0
    assert (ground * line).sum() > 0.0
    # a drift faster than the airspeed across the line leaves the plain bearing
    strong = crab_heading(pos, aim, np.array([[40.0, 0.0]]), np.array([15.0]))
    np.testing.assert_allclose(strong, np.arctan2(800.0, 60.0))


@pytest.mark.parametrize("wind", ["noise.wind_x_mps=-4", "noise.wind_x_mps=4"])
def test_slot_reaches_the_target_in_a_4_mps_crosswind(wind: str) -> None:
    """Pointing the nose at the target timed out in 8-10 % of these (passing it by metres)."""
    sc = load_scenario("keep", [wind])
    act, _ = controller_act_fn("slot", sc)
    res = evaluate(act, sc, 200, DEFAULT_EVAL_SEED)
    assert res.stats["success_rate"] >= 0.99
