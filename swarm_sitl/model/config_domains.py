"""The physical domain of every scenario number, checked as each field is read.

A value outside its field's domain is refused with an error naming the field the user
wrote and the domain, before the sections' own cross-checks run (which would otherwise name
another field, or let a flight start that cannot run: a million substeps, a step of 1e-300 s).
Fields without an entry here get :data:`ANY_MAGNITUDE`: a scenario of this stack has no
number beyond a million.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of its allowed range."""


ANY_MAGNITUDE = 1e6
"""the bound on any scenario number's magnitude without a domain of its own"""
MAX_SHOWN_CHARS = 80
"""an error quotes at most this much of what the user wrote"""

DOMAINS: dict[str, tuple[float, float]] = {
    "max_steps": (1, 100_000),
    "model.dt_s": (0.01, 5.0),
    "model.substeps": (1, 100),
    "model.g_mps2": (1.0, 30.0),
    "model.v_min_mps": (0.1, 200.0),
    "model.v_max_mps": (0.1, 200.0),
    "model.w_max_degps": (0.1, 720.0),
    "model.a_v_max_mps2": (0.01, 100.0),
    "model.alpha_phi_max_radps2": (0.01, 100.0),
    "disturbance.sigma_uv_mps": (0.0, 20.0),
    "disturbance.sigma_psi_radps": (0.0, 2.0),
    "disturbance.sigma_phi_radps": (0.0, 2.0),
    "disturbance.wind_x_mps": (-50.0, 50.0),
    "disturbance.wind_y_mps": (-50.0, 50.0),
    "sensor.pos_sigma_m": (0.0, 100.0),
    "sensor.heading_sigma_rad": (0.0, 3.2),
    "sensor.speed_sigma_mps": (0.0, 20.0),
    "comm.d_com_m": (0.1, 10_000.0),
    "comm.d_cra_m": (0.01, 1_000.0),
    "comm.ge_good_mean_s": (0.01, 10_000.0),
    "comm.ge_bad_mean_s": (0.01, 10_000.0),
    "formation.slot_length_m": (0.1, 10_000.0),
    "formation.goal_length_m": (0.1, 10_000.0),
    "formation.slot_bearing_deg": (-360.0, 360.0),
    "formation.goal_bearing_deg": (-360.0, 360.0),
    "target.radius_m": (0.1, 10_000.0),
    "obstacle.radius_m": (0.0, 10_000.0),
}
"""field -> (lowest, highest) allowed, both included; a list field bounds each entry"""


def show(value: object) -> str:
    """``value`` as an error quotes it: ASCII only (any byte the terminal cannot print is
    escaped) and at most :data:`MAX_SHOWN_CHARS` long."""
    text = ascii(value)
    if len(text) <= MAX_SHOWN_CHARS:
        return text
    return f"{text[:MAX_SHOWN_CHARS]}... ({len(text)} characters)"


def domain_error(name: str, value: float) -> str | None:
    """Why ``value`` is outside field ``name``'s domain, or None if it is inside."""
    lo, hi = DOMAINS.get(name, (-ANY_MAGNITUDE, ANY_MAGNITUDE))
    if lo <= value <= hi:
        return None
    return f"{name}: must be in [{lo:g}, {hi:g}], got {show(value)}"
