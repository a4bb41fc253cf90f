"""The batched reduced kinematic model (DESIGN.md section 3) as pure functions over arrays.

State arrays are shaped ``(..., 6)`` with the last axis ``(x_m, y_m, psi_rad, phi_rad,
speed_mps, w_radps)``; the env uses ``(num_envs, 6 uavs, 6)``. Actions are ``(..., 2)``:
``(a_v_mps2, alpha_phi_radps2)``. Noise rates are ``(..., 4)``: ``(eta_x, eta_y, eta_psi,
eta_phi)`` in m/s, m/s, rad/s, rad/s, held constant over one decision step.

Integration is semi-implicit Euler over ``substeps``: speed and roll rate are advanced first,
then roll and heading with the new rates, then position with the new heading and speed.
Speed, roll and roll rate saturate at their limits; a roll rate that pushes further into a
saturated roll is zeroed, as a real roll loop would stop at the limit.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from swarm_sitl.config import ModelConfig, NoiseConfig

X, Y, PSI, PHI, V, W = range(6)
STATE_DIM = 6
ACTION_DIM = 2
NOISE_DIM = 4


class ModelParams(NamedTuple):
    """Numeric limits of the model, in SI units (from ModelConfig)."""

    dt_s: float
    substeps: int
    g_mps2: float
    v_min_mps: float
    v_max_mps: float
    phi_max_rad: float
    w_max_radps: float
    a_v_max_mps2: float
    alpha_phi_max_radps2: float

    @classmethod
    def from_config(cls, cfg: ModelConfig) -> ModelParams:
        """Convert a ModelConfig (degrees) into SI parameters."""
        return cls(
            cfg.dt_s, cfg.substeps, cfg.g_mps2, cfg.v_min_mps, cfg.v_max_mps, cfg.phi_max_rad,
            cfg.w_max_radps, cfg.a_v_max_mps2, cfg.alpha_phi_max_radps2,
        )

    @property
    def action_max(self) -> np.ndarray:
        """Per-component action bound ``(a_v_max, alpha_phi_max)``."""
        return np.array([self.a_v_max_mps2, self.alpha_phi_max_radps2])


def clip_action(action: np.ndarray, p: ModelParams) -> np.ndarray:
    """Clip an action array to ``+-max`` per component."""
    amax = np.asarray(p.action_max, dtype=action.dtype)
    return np.clip(action, -amax, amax)


def step(state: np.ndarray, action: np.ndarray, eta: np.ndarray, p: ModelParams) -> np.ndarray:
    """Advance ``state`` by one decision step under ``action`` and noise rates ``eta``.

    Pure: returns a new array of the same shape and dtype; the action is clipped first.
    """
    dtype = state.dtype
    act = clip_action(np.asarray(action, dtype=dtype), p)
    h = dtype.type(p.dt_s / p.substeps)
    x, y, psi, phi, v, w = (state[..., k].copy() for k in range(STATE_DIM))
    a_v, alpha = act[..., 0], act[..., 1]
    ex, ey, epsi, ephi = (np.asarray(eta[..., k], dtype=dtype) for k in range(NOISE_DIM))
    g = dtype.type(p.g_mps2)
    for _ in range(p.substeps):
        v = np.clip(v + a_v * h, p.v_min_mps, p.v_max_mps)
        w = np.clip(w + alpha * h, -p.w_max_radps, p.w_max_radps)
        phi_new = phi + (w + ephi) * h
        # Roll stops at its limit, and the rate that pushed it there stops too.
        high, low = phi_new > p.phi_max_rad, phi_new < -p.phi_max_rad
        w = np.where((high & (w > 0)) | (low & (w < 0)), 0.0, w).astype(dtype, copy=False)
        phi = np.clip(phi_new, -p.phi_max_rad, p.phi_max_rad)
        psi = psi + (-(g / v) * np.tan(phi) + epsi) * h
        x = x + (v * np.cos(psi) + ex) * h
        y = y + (v * np.sin(psi) + ey) * h
    psi = np.mod(psi + np.pi, 2 * np.pi) - np.pi
    return np.stack([x, y, psi, phi, v, w], axis=-1).astype(dtype, copy=False)


class NoiseParams(NamedTuple):
    """Per-environment noise distribution: arrays shaped ``(num_envs,)``."""

    mean_x_mps: np.ndarray
    mean_y_mps: np.ndarray
    sigma_xy_mps: np.ndarray
    sigma_psi_radps: np.ndarray
    sigma_phi_radps: np.ndarray

    @classmethod
    def constant(cls, cfg: NoiseConfig, num_envs: int) -> NoiseParams:
        """The same noise distribution in every environment."""
        full = lambda v: np.full(num_envs, float(v))  # noqa: E731
        return cls(full(cfg.wind_x_mps), full(cfg.wind_y_mps), full(cfg.sigma_xy_mps),
                   full(cfg.sigma_psi_radps), full(cfg.sigma_phi_radps))


def draw_noise(
    rng: np.random.Generator, noise: NoiseParams, num_uavs: int, dtype: np.dtype = np.float64
) -> np.ndarray:
    """Draw one decision step of noise rates, shaped ``(num_envs, num_uavs, 4)``."""
    n = noise.sigma_xy_mps.shape[0]
    z = rng.standard_normal((n, num_uavs, NOISE_DIM))
    mean = np.stack([noise.mean_x_mps, noise.mean_y_mps, np.zeros(n), np.zeros(n)], axis=-1)
    sigma = np.stack([noise.sigma_xy_mps, noise.sigma_xy_mps, noise.sigma_psi_radps,
                      noise.sigma_phi_radps], axis=-1)
    return (mean[:, None, :] + sigma[:, None, :] * z).astype(dtype, copy=False)
