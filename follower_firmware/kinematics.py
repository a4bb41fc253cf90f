"""The swarm's flight limits and one substep of the reduced kinematic model
(docs/design.md, "The model"), as pure functions over arrays.

State ``(x_m, y_m, psi_rad, phi_rad, speed_mps, w_radps)``, command ``(a_v_mps2,
alpha_phi_radps2)``: ``dv/dt = a_v``, ``dw/dt = alpha_phi``, ``dphi/dt = w``,
``dpsi/dt = -(g / v) tan(phi)``, ``dx/dt = v cos(psi)``, ``dy/dt = v sin(psi)``.
A substep is semi-implicit Euler: speed and roll rate first, then roll and heading with the
new rates, then position with the new heading and speed. Speed, roll and roll rate saturate
at their limits; a roll rate that pushes further into a saturated roll is zeroed, as a real
roll loop would stop at the limit.

This is the lowest layer, so the world's step (``swarm_sitl.model.dynamics.step``), the
leader's prediction (``leader_brain.runtime.view.predict``) and the JSBSim reference model
(``follower_firmware.surfaces``) all integrate through these functions and cannot drift
apart. The operation order is the world's: its bits are pinned by the env and the lockstep
SITL parity tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from follower_firmware.swarm import G_MPS2


@dataclass(frozen=True)
class FlightLimits:
    """The one record of the swarm's flight envelope, in SI units: what the model saturates
    at, what an action may command, and the gravity of its turns. Defaults: the paper's
    (the shipped scenarios' ``[model]``)."""

    v_min_mps: float = 10.0
    v_max_mps: float = 25.0
    phi_max_rad: float = math.radians(35.0)
    """bank limit"""
    w_max_radps: float = math.radians(20.0)
    """roll-rate limit"""
    a_v_max_mps2: float = 1.5
    alpha_phi_max_radps2: float = 0.5
    g_mps2: float = G_MPS2

    def __post_init__(self) -> None:
        for name in ("v_min_mps", "v_max_mps", "phi_max_rad", "w_max_radps", "a_v_max_mps2",
                     "alpha_phi_max_radps2", "g_mps2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"flight limit {name} must be finite and > 0, got {value}")
        if self.v_min_mps > self.v_max_mps:
            raise ValueError(f"flight limit v_min_mps ({self.v_min_mps}) must be <= v_max_mps "
                             f"({self.v_max_mps})")
        if self.phi_max_rad >= math.pi / 2:
            raise ValueError(f"flight limit phi_max_rad must be below pi/2, got "
                             f"{self.phi_max_rad}")


class KinState(NamedTuple):
    """The model's state as one array per component (any common shape)."""

    x_m: np.ndarray
    y_m: np.ndarray
    psi_rad: np.ndarray
    phi_rad: np.ndarray
    speed_mps: np.ndarray
    w_radps: np.ndarray


def advance_rates(speed_mps: np.ndarray | float, w_radps: np.ndarray | float,
                  a_v_mps2: np.ndarray | float, alpha_phi_radps2: np.ndarray | float,
                  h_s: np.ndarray | float,
                  lim: FlightLimits) -> tuple[np.ndarray, np.ndarray]:
    """Speed and roll rate after ``h_s`` under the command, each saturated at its limit (a
    substep's first half; the JSBSim reference model flies it alone)."""
    # minimum(maximum()) is np.clip's arithmetic (NaN stays NaN) without its argument
    # handling, which costs more than the arithmetic on the env's and prediction's arrays
    speed: np.ndarray = np.minimum(np.maximum(speed_mps + a_v_mps2 * h_s, lim.v_min_mps),
                                   lim.v_max_mps)
    w: np.ndarray = np.minimum(np.maximum(w_radps + alpha_phi_radps2 * h_s, -lim.w_max_radps),
                               lim.w_max_radps)
    return speed, w


def advance_rates_scalar(speed_mps: float, w_radps: float, a_v_mps2: float,
                         alpha_phi_radps2: float, h_s: float,
                         lim: FlightLimits) -> tuple[float, float]:
    """:func:`advance_rates` for one UAV on Python floats, bit for bit the same: the same
    arithmetic, and ``min(max(x, lo), hi)`` with ``x`` first keeps a NaN as
    ``np.minimum(np.maximum())`` does. The surface loops run it at the airframe's rate, where
    numpy's cost per call on a scalar is most of the reference model's time."""
    speed = min(max(speed_mps + a_v_mps2 * h_s, lim.v_min_mps), lim.v_max_mps)
    w = min(max(w_radps + alpha_phi_radps2 * h_s, -lim.w_max_radps), lim.w_max_radps)
    return speed, w


def substep(s: KinState, a_v_mps2: np.ndarray, alpha_phi_radps2: np.ndarray,
            h_s: np.ndarray | float, lim: FlightLimits, eta_psi_radps: np.ndarray | None = None,
            eta_phi_radps: np.ndarray | None = None) -> KinState:
    """The state ``h_s`` later (a scalar, or one step per element) under the command and,
    if given, the heading and roll noise rates; new arrays in the dtype of ``s`` (give
    ``h_s`` in that dtype too)."""
    v, w = advance_rates(s.speed_mps, s.w_radps, a_v_mps2, alpha_phi_radps2, h_s, lim)
    would = w * h_s + s.phi_rad
    if eta_phi_radps is not None:
        would = would + eta_phi_radps * h_s
    phi = np.minimum(np.maximum(would, -lim.phi_max_rad), lim.phi_max_rad)
    # Roll stops at its limit, and the rate that pushed it there stops too.
    beyond = would != phi
    if beyond.any():
        w = np.where(beyond & (w * would > 0), 0.0, w)
    psi = s.psi_rad - np.tan(phi) * (h_s * lim.g_mps2) / v
    if eta_psi_radps is not None:
        psi = psi + eta_psi_radps * h_s
    vh = v * h_s
    return KinState(s.x_m + np.cos(psi) * vh, s.y_m + np.sin(psi) * vh, psi, phi, v, w)


def air_velocity(state: np.ndarray) -> np.ndarray:
    """Velocity ``(..., 2)`` through the air of states ``(..., 6)``: airspeed along the
    heading."""
    # written into one array rather than np.stack-ed: the same products, ~2 us less a call
    # on the leader's one state
    vel = np.empty((*state.shape[:-1], 2))
    np.cos(state[..., 2], out=vel[..., 0])
    np.sin(state[..., 2], out=vel[..., 1])
    vel *= state[..., 4:5]
    return vel
