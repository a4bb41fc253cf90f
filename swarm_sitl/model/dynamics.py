"""The batched reduced kinematic model (docs/design.md, "The model") as pure functions over arrays.

State arrays are shaped ``(..., 6)`` with the last axis ``(x_m, y_m, psi_rad, phi_rad,
speed_mps, w_radps)``; the env uses ``(num_envs, 6 uavs, 6)``. Actions are ``(..., 2)``:
``(a_v_mps2, alpha_phi_radps2)``. Noise rates are ``(..., 4)``: ``(eta_x, eta_y, eta_psi,
eta_phi)`` in m/s, m/s, rad/s, rad/s, held constant over one decision step: ``(eta_x, eta_y)``
is the wind (steady plus Dryden turbulence, :mod:`swarm_sitl.model.turbulence`), so the
ground velocity is the air velocity plus the wind.

A decision step is ``substeps`` of the firmware's one substep
(:func:`follower_firmware.kinematics.substep`: semi-implicit Euler, saturating speed, roll
and roll rate, a roll rate stopped at the bank limit), the leader's prediction's too.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import DTypeLike

from follower_firmware.kinematics import FlightLimits, KinState, substep
from follower_firmware.swarm import wrap_angle
from swarm_sitl.model import turbulence
from swarm_sitl.model.config import ModelConfig

X, Y, PSI, PHI, V, W = range(6)
STATE_DIM = 6
ACTION_DIM = 2
NOISE_DIM = 4


class ModelParams(NamedTuple):
    """The model's integration and its flight limits, in SI units (from ModelConfig)."""

    dt_s: float
    substeps: int
    limits: FlightLimits

    @classmethod
    def from_config(cls, cfg: ModelConfig) -> ModelParams:
        """Convert a ModelConfig (degrees) into SI parameters."""
        return cls(cfg.dt_s, cfg.substeps, cfg.limits)

    @property
    def action_max(self) -> np.ndarray:
        """Per-component action bound ``(a_v_max, alpha_phi_max)``."""
        return np.array([self.limits.a_v_max_mps2, self.limits.alpha_phi_max_radps2])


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
    s = KinState(*np.ascontiguousarray(np.moveaxis(state, -1, 0), dtype=dtype))
    a_v, alpha = np.ascontiguousarray(np.moveaxis(act, -1, 0))
    ex, ey, epsi, ephi = np.ascontiguousarray(np.moveaxis(np.asarray(eta, dtype=dtype), -1, 0))
    for _ in range(p.substeps):
        s = substep(s, a_v, alpha, h, p.limits, epsi, ephi)
    # The drift rates are constant over the step, so they integrate exactly outside the loop.
    x = s.x_m + ex * h * p.substeps
    y = s.y_m + ey * h * p.substeps
    return np.stack((x, y, wrap_angle(s.psi_rad), s.phi_rad, s.speed_mps, s.w_radps), axis=-1)


class NoiseParams(NamedTuple):
    """Per-environment disturbance: arrays shaped ``(num_envs,)`` unless noted."""

    mean_x_mps: np.ndarray
    """steady wind, east"""
    mean_y_mps: np.ndarray
    """steady wind, north"""
    sigma_xy_mps: np.ndarray
    """Dryden horizontal turbulence intensity sigma_u = sigma_v"""
    sigma_psi_radps: np.ndarray
    sigma_phi_radps: np.ndarray
    tau_s: np.ndarray
    """the turbulence's time constant L_u / V at the nominal airspeed"""
    step_s: np.ndarray
    """the decision step the field is drawn at"""
    rho: np.ndarray
    """the correlation of two UAVs' gusts (the share of the swarm's field in each)"""
    gust0: np.ndarray
    """``(num_envs, num_uavs + 1, 3)`` the field's state at the episode's start"""


class NoiseFilter(NamedTuple):
    """What :func:`draw_noise` derives from :class:`NoiseParams` alone: constant over an
    episode, so a caller stepping many may compute it once per episode
    (:func:`noise_filter`) instead of at every step."""

    axis_rad: np.ndarray
    """``(num_envs,)`` the turbulence's longitudinal axis (``turbulence.mean_wind_axis``)"""
    gust: turbulence.GustFilter
    """the field's discrete filters over one step (``turbulence.gust_filter``)"""


def noise_filter(noise: NoiseParams) -> NoiseFilter:
    """The per-episode constants of :func:`draw_noise` for ``noise``."""
    return NoiseFilter(turbulence.mean_wind_axis(noise.mean_x_mps, noise.mean_y_mps),
                       turbulence.gust_filter(noise.sigma_xy_mps, noise.tau_s, noise.step_s))


def draw_noise(
    rng: np.random.Generator, noise: NoiseParams, gust: np.ndarray,
    dtype: DTypeLike = np.float64, filt: NoiseFilter | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One decision step of noise rates ``(num_envs, num_uavs, 4)`` from the field's state
    ``gust`` ``(num_envs, num_uavs + 1, 3)``, and the field's state one step on.

    ``(eta_x, eta_y)`` is the steady wind plus the turbulence now; the heading and roll
    rates are white noise. One ``(num_envs, num_uavs + 1, 5)`` standard-normal draw per
    step: the field's three innovations, then heading and roll (the shared row's unused).
    ``filt`` is :func:`noise_filter` of ``noise`` if the caller keeps it (the same numbers).
    """
    n, rows = gust.shape[0], gust.shape[1]
    f = noise_filter(noise) if filt is None else filt
    z = rng.standard_normal((n, rows, 5))
    gx, gy = turbulence.uav_gusts(gust, f.axis_rad, noise.rho)
    eta = np.stack([noise.mean_x_mps[:, None] + gx, noise.mean_y_mps[:, None] + gy,
                    noise.sigma_psi_radps[:, None] * z[:, :-1, 3],
                    noise.sigma_phi_radps[:, None] * z[:, :-1, 4]], axis=-1)
    return eta.astype(dtype, copy=False), turbulence.advance_gusts(gust, z[..., :3], f.gust)
