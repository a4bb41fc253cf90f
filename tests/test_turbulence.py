"""The disturbance: MIL-F-8785C's low-altitude Dryden levels, a field whose statistics are
the standard's, drawn from the reset seed alone, and flown as wind by the kinematic model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leader_brain.learning.core import FormationCore
from swarm_sitl.model import turbulence
from swarm_sitl.model.config import ConfigError, load_scenario
from swarm_sitl.model.dynamics import NoiseParams, draw_noise

FT = 0.3048


def test_low_altitude_forms_meet_the_medium_altitude_ones_at_1000_ft() -> None:
    # At 1000 ft the standard's low-altitude forms give L_u = L_w = 1000 ft and
    # sigma_u = sigma_w, where its medium-altitude model takes over (JSBSim's FGWinds too).
    lv = turbulence.low_altitude(1000 * FT, 10.0)
    assert lv.length_uv_m == pytest.approx(1000 * FT, rel=1e-9)
    assert lv.length_w_m == pytest.approx(1000 * FT, rel=1e-9)
    assert lv.sigma_uv_mps == pytest.approx(lv.sigma_w_mps, rel=1e-9) == pytest.approx(1.0)


def test_levels_at_100_m_scale_with_the_wind_at_20_ft() -> None:
    light, moderate, severe = (turbulence.level(n, 100.0)
                               for n in ("light", "moderate", "severe"))
    assert light.sigma_w_mps == pytest.approx(0.1 * 15 * 1852 / 3600)
    assert moderate.sigma_uv_mps == pytest.approx(2 * light.sigma_uv_mps)
    assert severe.sigma_uv_mps == pytest.approx(3 * light.sigma_uv_mps)
    # Below 1000 ft the horizontal gusts are stronger than the vertical, and longer.
    assert 1.3 < light.sigma_uv_mps / light.sigma_w_mps < 1.5
    assert 250 < light.length_uv_m < 280 and light.length_w_m == pytest.approx(100.0)
    assert turbulence.level("none", 100.0).sigma_uv_mps == 0.0
    with pytest.raises(ValueError, match="got 'gusty'"):
        turbulence.level("gusty", 100.0)


def _field(sigma: float, tau_s: float, dt_s: float, steps: int,
           n: int = 4000) -> np.ndarray:
    """``steps + 1`` states of ``n`` independent fields, ``(steps + 1, n, 2)`` as (u, v)."""
    rng = np.random.default_rng(3)
    s, tau = np.full(n, sigma), np.full(n, tau_s)
    gust = turbulence.initial_gusts(rng.standard_normal((n, 1, 3)), s)
    f = turbulence.gust_filter(s, tau, dt_s)
    out = []
    for _ in range(steps + 1):
        # Axis pi/2: east is -v, north is u.
        gx, gy = turbulence.gust_xy(gust, np.full(n, math.pi / 2))
        out.append(np.stack([gy[:, 0], -gx[:, 0]], axis=-1))
        gust = turbulence.advance_gusts(gust, rng.standard_normal((n, 1, 3)), f)
    return np.asarray(out)


@pytest.mark.parametrize("dt_s", [0.5, 2.0])
def test_the_field_has_the_drydens_variance_and_correlation_at_any_step(dt_s: float) -> None:
    sigma, tau = 2.0, 10.0
    lags = [1, 4, 10]
    w = _field(sigma, tau, dt_s, max(lags))
    # Stationary from the first step: sigma^2 at the start and at the end.
    for k in (0, max(lags)):
        assert np.var(w[k], axis=0) == pytest.approx([sigma**2, sigma**2], rel=0.08)
    for k in lags:
        s = k * dt_s / tau
        r_u = np.mean(w[0, :, 0] * w[k, :, 0]) / sigma**2
        r_v = np.mean(w[0, :, 1] * w[k, :, 1]) / sigma**2
        assert r_u == pytest.approx(math.exp(-s), abs=0.05)
        assert r_v == pytest.approx(math.exp(-s) * (1 - s / 2), abs=0.05)


def test_the_wind_a_uav_flies_is_correlated_in_time_and_as_strong_as_its_level() -> None:
    # What a decision step's (eta_x, eta_y) now is: the steady wind plus gusts that last
    # L_u / V (about 17 s at 100 m and 15 m/s), not a fresh displacement every step.
    sc = load_scenario("keep", ["noise.turbulence='moderate'", "noise.wind_x_mps=3"])
    core = FormationCore(sc, 400)
    core.reset(seed=11)
    etas = []
    for _ in range(4):
        etas.append(draw_noise(core.rng, core.noise, core.gust)[0])
        _, core.gust = draw_noise(core.rng, core.noise, core.gust)
    e = np.asarray(etas)[..., :2]  # (4 draws two steps apart, env, uav, xy)
    sigma = turbulence.level("moderate", 100.0).sigma_uv_mps
    assert np.mean(e[..., 0]) == pytest.approx(3.0, abs=0.3)
    assert np.std(e[0, ..., 0]) == pytest.approx(sigma, rel=0.1)
    lag1 = np.corrcoef(e[0, ..., 1].ravel(), e[1, ..., 1].ravel())[0, 1]
    assert lag1 > 0.9


def test_the_field_is_drawn_from_the_reset_seed_alone() -> None:
    sc = load_scenario("keep", ["noise.sigma_xy_mps=1.5"])
    a, b = FormationCore(sc, 3), FormationCore(sc, 3)
    a.reset(seed=5)
    b.reset(seed=99)
    b.reset(seed=5)
    assert np.array_equal(a.gust, b.gust)
    for _ in range(5):
        a.step(np.zeros((3, 6, 2)))
        b.step(np.zeros((3, 6, 2)))
        assert np.array_equal(a.gust, b.gust)
    assert np.array_equal(a.state, b.state)


def test_calm_air_is_calm() -> None:
    sc = load_scenario("keep", ["noise.turbulence='none'", "noise.wind_y_mps=-2"])
    core = FormationCore(sc, 2)
    core.reset(seed=1)
    assert isinstance(core.noise, NoiseParams)
    eta, _ = draw_noise(core.rng, core.noise, core.gust)
    assert np.array_equal(eta[..., 0], np.zeros((2, 6)))
    assert np.array_equal(eta[..., 1], np.full((2, 6), -2.0))


@pytest.mark.parametrize("override, message", [
    ("noise.turbulence='gusty'", "noise.turbulence: must be one of none, light, moderate, "
                                 "severe (or empty), got 'gusty'"),
    ("noise.alt_m=900", "noise.alt_m: must be in [0, 304.8]"),
])
def test_a_bad_turbulence_is_one_line_naming_it(override: str, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_scenario("keep", [override])
    assert message in str(err.value) and "\n" not in str(err.value)


def test_uavs_share_most_of_their_gusts_as_their_spacing_and_the_scale_length_say() -> None:
    # Slots 20-40 m apart in a field of L_u ~ 263 m: two UAVs' gusts correlate by about
    # exp(-d / L_u) ~ 0.87, each keeping the full intensity of its level.
    sc = load_scenario("keep", ["noise.turbulence='light'"])
    core = FormationCore(sc, 3000)
    core.reset(seed=2)
    eta, _ = draw_noise(core.rng, core.noise, core.gust)
    east = eta[..., 0]
    sigma = turbulence.level("light", 100.0).sigma_uv_mps
    assert np.std(east, axis=0) == pytest.approx(np.full(6, sigma), rel=0.06)
    rho = core.noise.rho[0]
    assert 0.8 < rho < 0.95
    assert np.corrcoef(east[:, 1], east[:, 4])[0, 1] == pytest.approx(rho, abs=0.03)
