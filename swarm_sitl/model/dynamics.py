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
from numpy.typing import DTypeLike

from follower_firmware.swarm import wrap_angle
from swarm_sitl.model.config import ModelConfig, NoiseConfig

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
    clipped: np.ndarray = np.clip(action, -amax, amax)
    return clipped


def step(state: np.ndarray, action: np.ndarray, eta: np.ndarray, p: ModelParams) -> np.ndarray:
    """Advance ``state`` by one decision step under ``action`` and noise rates ``eta``.

    Pure: returns a new array of the same shape and dtype; the action is clipped first.
    """
    dtype = state.dtype
    act = clip_action(np.asarray(action, dtype=dtype), p)
    h = dtype.type(p.dt_s / p.substeps)
    # Contiguous per-component arrays: strided views of the last axis are several times slower.
    comp = np.ascontiguousarray(np.moveaxis(state, -1, 0), dtype=dtype)
    x, y, psi, phi, v, w = comp
    dv, dw = np.ascontiguousarray(np.moveaxis(act, -1, 0)) * h
    ex, ey, epsi, ephi = np.ascontiguousarray(np.moveaxis(np.asarray(eta, dtype=dtype), -1, 0)) * h
    gh = dtype.type(p.g_mps2) * h
    tmp = np.empty_like(x)
    vh = np.empty_like(x)
    for _ in range(p.substeps):
        np.clip(v + dv, p.v_min_mps, p.v_max_mps, out=v)
        np.clip(w + dw, -p.w_max_radps, p.w_max_radps, out=w)
        np.multiply(w, h, out=tmp)
        tmp += phi
        tmp += ephi
        np.clip(tmp, -p.phi_max_rad, p.phi_max_rad, out=phi)
        # Roll stops at its limit, and the rate that pushed it there stops too.
        if (tmp != phi).any():
            w[(tmp != phi) & (w * tmp > 0)] = 0.0
        np.tan(phi, out=tmp)
        tmp *= gh
        tmp /= v
        psi -= tmp
        psi += epsi
        np.multiply(v, h, out=vh)
        np.cos(psi, out=tmp)
        tmp *= vh
        x += tmp
        np.sin(psi, out=tmp)
        tmp *= vh
        y += tmp
    # The drift rates are constant over the step, so they integrate exactly outside the loop.
    x += ex * p.substeps
    y += ey * p.substeps
    comp[PSI] = wrap_angle(psi)
    # The rows as a sequence, as np.stack iterates them anyway (its stubs take no ndarray).
    return np.stack(tuple(comp), axis=-1)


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
        def full(v: float) -> np.ndarray:
            return np.full(num_envs, float(v))

        return cls(full(cfg.wind_x_mps), full(cfg.wind_y_mps), full(cfg.sigma_xy_mps),
                   full(cfg.sigma_psi_radps), full(cfg.sigma_phi_radps))


def draw_noise(
    rng: np.random.Generator, noise: NoiseParams, num_uavs: int, dtype: DTypeLike = np.float64
) -> np.ndarray:
    """Draw one decision step of noise rates, shaped ``(num_envs, num_uavs, 4)``."""
    n = noise.sigma_xy_mps.shape[0]
    z = rng.standard_normal((n, num_uavs, NOISE_DIM))
    mean = np.stack([noise.mean_x_mps, noise.mean_y_mps, np.zeros(n), np.zeros(n)], axis=-1)
    sigma = np.stack([noise.sigma_xy_mps, noise.sigma_xy_mps, noise.sigma_psi_radps,
                      noise.sigma_phi_radps], axis=-1)
    return (mean[:, None, :] + sigma[:, None, :] * z).astype(dtype, copy=False)
