"""Steady wind plus Dryden turbulence in physical units, as pure array functions.

The disturbance every backend flies: the air moves at a steady mean wind plus a seeded
Dryden turbulence field, and a UAV's ground velocity is its air velocity plus that wind.
The kinematic model adds it to the airspeed vector; the JSBSim backend writes it into the
FDM's atmosphere (``atmosphere/wind-north-fps``, ``wind-east-fps``), so both fly the same air.

Intensity and scale length follow the low-altitude (below 1000 ft) forms of MIL-F-8785C
(Fig. 10 and 11), the same ones JSBSim's ``FGWinds`` uses for its ``ttMilspec`` and
``ttTustin`` turbulence (src/models/atmosphere/FGWinds.cpp, ``FGWinds::Turbulence``), in feet:

    L_u = L_v = h / (0.177 + 0.000823 h)^1.2,   L_w = h
    sigma_w = 0.1 W20,   sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

with ``W20`` the wind speed 20 ft above ground that names the level: light 15 kt,
moderate 30 kt, severe 45 kt (MIL-F-8785C 3.7.3.2). As in JSBSim, the longitudinal axis ``u``
is the mean wind's direction (``psiw``; north in calm air) and ``v`` is horizontal, across it.

The spectra are the standard's Dryden forms, flown through with Taylor's frozen-field
hypothesis at the nominal airspeed ``V`` (time constant ``T = L_u / V``): ``u`` has
``H_u(s) ~ 1 / (1 + T s)`` and ``v`` has ``H_v(s) ~ (1 + sqrt(3) T s) / (1 + T s)^2``
(MIL-HDBK-1797 writes the same with ``L_v = L_u / 2``). They are discretized exactly for a
white-noise input over one decision step (a first-order and a second-order Gauss-Markov
process), so the field's variance and correlation do not depend on the step; JSBSim's
``ttMilspec`` instead steps a first-order Euler form of both at its FDM rate. The
autocorrelations are ``sigma^2 exp(-tau/T)`` for ``u`` and ``sigma^2 exp(-tau/T)(1 - tau/2T)``
for ``v``.

The planar model has no vertical axis, so the vertical gust ``w`` is not flown on either
backend (both fly the same horizontal air). UAVs 20-40 m apart in a field whose ``L_u`` is
about 260 m at 100 m share most of their gusts: each UAV's wind is a field shared by the
swarm plus one of its own, both Dryden with the same spectra, mixed so that any two UAVs'
gusts correlate by ``rho = exp(-d / L_u)`` (u's spatial correlation) at the formation's mean
separation ``d``; each UAV's own gust keeps the standard's variance and spectrum.

The field's state is ``(u, p, q)`` per row (``v = sqrt(3) p + (1 - sqrt(3)) q``), shaped
``(..., U + 1, 3)``: a row per UAV and the shared row last. It starts drawn from its
stationary distribution, so the first step is as gusty as any other.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

FT_M = 0.3048
KNOT_MPS = 1852.0 / 3600.0
LEVEL_W20_KT: dict[str, float] = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
"""MIL-F-8785C's low-altitude turbulence levels: the wind speed 20 ft above ground, knots"""
LOW_ALTITUDE_MAX_M = 1000.0 * FT_M
"""the standard's low-altitude forms hold up to 1000 ft"""
MIN_ALTITUDE_M = 10.0 * FT_M
"""heights below 10 ft are clipped to it (as JSBSim does): L_w = h would vanish"""
GUST_DIM = 3
SQRT3 = math.sqrt(3.0)


class DrydenLevel(NamedTuple):
    """The standard's intensities and scale lengths at one height, SI units."""

    sigma_uv_mps: float
    """horizontal intensity, sigma_u = sigma_v"""
    sigma_w_mps: float
    """vertical intensity (not flown by the planar model)"""
    length_uv_m: float
    """horizontal scale length L_u = L_v (MIL-F-8785C notation)"""
    length_w_m: float


def low_altitude(alt_m: float, w20_mps: float) -> DrydenLevel:
    """MIL-F-8785C's low-altitude Dryden intensities and scale lengths at ``alt_m`` above
    ground for a wind of ``w20_mps`` at 20 ft."""
    if not 0.0 <= alt_m <= LOW_ALTITUDE_MAX_M:
        raise ValueError(f"low-altitude turbulence needs 0 <= alt_m <= "
                         f"{LOW_ALTITUDE_MAX_M:.1f} (1000 ft), got {alt_m}")
    h_ft = max(alt_m, MIN_ALTITUDE_M) / FT_M
    k = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * w20_mps
    return DrydenLevel(sigma_uv_mps=sigma_w / k ** 0.4, sigma_w_mps=sigma_w,
                       length_uv_m=h_ft / k ** 1.2 * FT_M, length_w_m=h_ft * FT_M)


def level(name: str, alt_m: float) -> DrydenLevel:
    """The named level (``none``, ``light``, ``moderate``, ``severe``) at ``alt_m``."""
    if name not in LEVEL_W20_KT:
        raise ValueError(f"turbulence level must be one of {', '.join(LEVEL_W20_KT)}, "
                         f"got {name!r}")
    return low_altitude(alt_m, LEVEL_W20_KT[name] * KNOT_MPS)


class GustFilter(NamedTuple):
    """One decision step of the exact discrete Dryden filters, per env ``(N,)`` arrays."""

    a_u: np.ndarray
    """u's decay over one step"""
    b_u: np.ndarray
    """u's innovation standard deviation"""
    decay: np.ndarray
    """(p, q)'s decay e^(-h/T) over one step"""
    shear: np.ndarray
    """the q <- p coupling over one step, relative to the decay: h / T"""
    chol: np.ndarray
    """``(N, 3)``: the (p, q) innovation covariance's Cholesky factor l00, l10, l11"""


def gust_filter(sigma_mps: np.ndarray, tau_s: np.ndarray,
                dt_s: np.ndarray | float) -> GustFilter:
    """The filters of intensity ``sigma_mps`` and time constant ``tau_s = L_u / V`` (both
    ``(N,)``; ``tau_s > 0``) over a step of ``dt_s``."""
    sigma = np.asarray(sigma_mps, dtype=float)
    r = dt_s / np.asarray(tau_s, dtype=float)
    e1, e2 = np.exp(-r), np.exp(-2.0 * r)
    # The integral over one step of e^(A t) B B' e^(A' t) for the (p, q) cascade, in units of
    # sigma^2 (the input intensity that makes var v = sigma^2): closed form, A = (-1 0; 1 -1)/T.
    q00 = (1.0 - e2) / 2.0
    q01 = (1.0 - e2 * (1.0 + 2.0 * r)) / 4.0
    q11 = (1.0 - e2 * (1.0 + 2.0 * r + 2.0 * r * r)) / 4.0
    l00 = np.sqrt(q00)
    l10 = q01 / l00
    l11 = np.sqrt(np.maximum(q11 - l10 * l10, 0.0))
    chol = sigma[:, None] * np.stack([l00, l10, l11], axis=-1)
    return GustFilter(e1, sigma * np.sqrt(1.0 - e2), e1, r, chol)


def initial_gusts(z: np.ndarray, sigma_mps: np.ndarray) -> np.ndarray:
    """The field's state ``(N, U, 3)`` drawn from its stationary distribution, from standard
    normals ``z`` ``(N, U, 3)`` and intensities ``(N,)``."""
    s = np.asarray(sigma_mps, dtype=float)[:, None]
    # Stationary covariance of (p, q) in units of sigma^2: ((1/2, 1/4), (1/4, 1/4)).
    u = s * z[..., 0]
    p = s * math.sqrt(0.5) * z[..., 1]
    q = s * (math.sqrt(0.125) * z[..., 1] + math.sqrt(0.125) * z[..., 2])
    return np.stack([u, p, q], axis=-1)


def advance_gusts(gust: np.ndarray, z: np.ndarray, f: GustFilter) -> np.ndarray:
    """The field's state one step on, from ``gust`` ``(N, U, 3)`` and standard normals ``z``
    ``(N, U, 3)``."""
    u = f.a_u[:, None] * gust[..., 0] + f.b_u[:, None] * z[..., 0]
    d = f.decay[:, None]
    p0 = gust[..., 1]
    p = d * p0 + f.chol[:, None, 0] * z[..., 1]
    q = (d * (gust[..., 2] + f.shear[:, None] * p0) + f.chol[:, None, 1] * z[..., 1]
         + f.chol[:, None, 2] * z[..., 2])
    return np.stack([u, p, q], axis=-1)


def gust_xy(gust: np.ndarray, axis_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The turbulence's (east, north) components ``(N, U)`` from the state, ``u`` along
    ``axis_rad`` ``(N,)`` (counter-clockwise from east) and ``v`` to its left."""
    u = gust[..., 0]
    v = SQRT3 * gust[..., 1] + (1.0 - SQRT3) * gust[..., 2]
    c, s = np.cos(axis_rad)[:, None], np.sin(axis_rad)[:, None]
    return c * u - s * v, s * u + c * v


def shared_fraction(separation_m: float, length_m: float) -> float:
    """``rho``: the correlation of two UAVs' gusts ``separation_m`` apart, u's spatial
    correlation ``exp(-d / L_u)``."""
    return math.exp(-separation_m / length_m)


def uav_gusts(gust: np.ndarray, axis_rad: np.ndarray,
              rho: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every UAV's turbulence (east, north) ``(N, U)`` from the state ``(N, U + 1, 3)``:
    ``sqrt(rho)`` of the shared row plus ``sqrt(1 - rho)`` of its own."""
    gx, gy = gust_xy(gust, axis_rad)
    a, b = np.sqrt(rho)[:, None], np.sqrt(1.0 - rho)[:, None]
    return a * gx[:, -1:] + b * gx[:, :-1], a * gy[:, -1:] + b * gy[:, :-1]


def mean_wind_axis(wind_x_mps: np.ndarray, wind_y_mps: np.ndarray) -> np.ndarray:
    """The turbulence's longitudinal axis: the mean wind's direction, north in calm air
    (JSBSim's ``psiw`` defaults to north)."""
    calm = np.hypot(wind_x_mps, wind_y_mps) == 0.0
    axis: np.ndarray = np.where(calm, math.pi / 2, np.arctan2(wind_y_mps, wind_x_mps))
    return axis
