"""Invariants of the kinematic model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm_sitl.model.config import ModelConfig
from swarm_sitl.model.dynamics import PHI, PSI, ModelParams, V, W, X, Y, step

P = ModelParams.from_config(ModelConfig())


def _state(n: int = 1, psi: float = math.pi / 2, phi: float = 0.0, v: float = 15.0,
           w: float = 0.0) -> np.ndarray:
    s = np.zeros((n, 6, 6))
    s[..., PSI], s[..., PHI], s[..., V], s[..., W] = psi, phi, v, w
    return s


def _zeros(n: int = 1) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((n, 6, 2)), np.zeros((n, 6, 4))


@pytest.mark.parametrize("psi", [0.0, 0.7, math.pi / 2, -2.0])
def test_straight_noise_free_flight_moves_v_dt(psi: float) -> None:
    a, eta = _zeros()
    out = step(_state(psi=psi), a, eta, P)
    assert out[0, 0, X] == pytest.approx(15.0 * 0.5 * math.cos(psi), abs=1e-12)
    assert out[0, 0, Y] == pytest.approx(15.0 * 0.5 * math.sin(psi), abs=1e-12)
    assert out[0, 0, PSI] == pytest.approx(psi, abs=1e-15)


@pytest.mark.parametrize(("phi", "v"), [(0.3, 15.0), (-0.5, 20.0), (0.1, 11.0)])
def test_steady_turn_rate(phi: float, v: float) -> None:
    a, eta = _zeros()
    out = step(_state(phi=phi, v=v), a, eta, P)
    rate = (out[0, 0, PSI] - math.pi / 2) / P.dt_s
    assert rate == pytest.approx(-(9.81 / v) * math.tan(phi), rel=1e-12)


def test_speed_roll_and_rate_saturate() -> None:
    s = _state(v=24.5, phi=0.55, w=0.3)
    a = np.tile([10.0, 10.0], (1, 6, 1))  # far beyond the action limits: clipped
    s = step(s, a, np.zeros((1, 6, 4)), P)
    for _ in range(20):
        s = step(s, a, np.zeros((1, 6, 4)), P)
        assert np.all(s[..., V] <= P.limits.v_max_mps)
        assert np.all(np.abs(s[..., PHI]) <= P.limits.phi_max_rad + 1e-15)
        assert np.all(np.abs(s[..., W]) <= P.limits.w_max_radps + 1e-15)
    assert np.allclose(s[..., V], P.limits.v_max_mps)
    assert np.allclose(s[..., PHI], P.limits.phi_max_rad)
    low = step(_state(v=10.2), np.tile([-10.0, 0.0], (1, 6, 1)), np.zeros((1, 6, 4)), P)
    assert np.allclose(low[..., V], P.limits.v_min_mps)


def test_acceleration_integrates_within_the_step() -> None:
    # docs/paper.md, "Corrections", Eq. 5: dv/dt = a_v acts during the step, not as a v*cos term.
    s = _state(psi=0.0)
    out = step(s, np.tile([1.0, 0.0], (1, 6, 1)), np.zeros((1, 6, 4)), P)
    assert out[0, 0, V] == pytest.approx(15.5)
    exact = 15.0 * 0.5 + 0.5 * 1.0 * 0.25
    assert abs(out[0, 0, X] - exact) < 0.5 * 1.0 * 0.25 / P.substeps + 1e-12


def test_noise_mean_is_a_wind_drift() -> None:
    a, eta = _zeros()
    eta[..., 0] = 2.0
    out = step(_state(), a, eta, P)
    assert out[0, 0, X] == pytest.approx(2.0 * 0.5)


def test_float32_option_keeps_dtype_and_agrees() -> None:
    a, eta = _zeros()
    s64 = _state(phi=0.2)
    out32 = step(s64.astype(np.float32), a, eta, P)
    assert out32.dtype == np.float32
    assert np.allclose(out32, step(s64, a, eta, P), atol=1e-4)


def test_step_is_pure() -> None:
    s = _state(phi=0.2)
    before = s.copy()
    step(s, np.ones((1, 6, 2)), np.ones((1, 6, 4)), P)
    assert np.array_equal(s, before)
