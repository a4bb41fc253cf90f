"""The inner loop: from the latest valid setpoint (or the failsafe mode) to the vehicle command.

Command = (a_v_mps2, alpha_phi_radps2), both clipped to their limits.

* GUIDED, exact setpoint, within ``uplink_period_s`` of its arrival: the exact accelerations
  it carries, held constant (so a lockstep follower flies the env's action).
* GUIDED, exact setpoint older than that (the next one was lost or is late): hold bank and
  speed, :func:`hold_command` (the env flies the same).
* GUIDED, a setpoint with only roll rate and thrust: keep its a_v and track its roll rate,
  ``alpha = k_rate_hz * (roll_rate - w)``.
* GUIDED before any setpoint: a_v = 0, track roll rate 0.
* FBWB: bank target 0, CIRCLE: bank target ``loiter_bank_rad``; roll-rate
  target ``k_bank_hz * (bank - phi)`` (within ±w_max), speed held at cruise by
  ``a_v = k_speed_hz * (v_cruise - v)``.
"""

from __future__ import annotations

import numpy as np

from follower_firmware.failsafe import Mode
from follower_firmware.messages import Setpoint
from follower_firmware.params import FirmwareParams

_EPS_S = 1e-9


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


def _track_rate(rate_radps: float, w_radps: float, p: FirmwareParams) -> float:
    return _clip(p.k_rate_hz * (rate_radps - w_radps), p.alpha_phi_max_radps2)


def hold_command(w_radps: np.ndarray, period_s: float,
                 alpha_max_radps2: float) -> np.ndarray:
    """What a follower flies without a fresh exact setpoint: ``(..., 2)``, speed held
    (``a_v = 0``) and the roll rate brought to zero over one period (the bank held), so a
    lost setpoint leaves the vehicle in its turn instead of rolling on. The env and the
    firmware (:func:`inner_loop`) both use it, per decision step."""
    alpha = np.clip(-np.asarray(w_radps) / period_s, -alpha_max_radps2, alpha_max_radps2)
    return np.stack([np.zeros_like(alpha), alpha], axis=-1)


def inner_loop(mode: Mode, setpoint: Setpoint | None, setpoint_s: float, now_s: float,
               state: np.ndarray, params: FirmwareParams) -> tuple[float, float]:
    """(a_v_mps2, alpha_phi_radps2) for the vehicle at ``now_s`` (rules in the module doc)."""
    phi, v, w = float(state[3]), float(state[4]), float(state[5])
    p = params
    if mode == Mode.GUIDED:
        if setpoint is None:
            return 0.0, _track_rate(0.0, w, p)
        if setpoint.alpha_phi_radps2 is not None:
            if now_s - setpoint_s < p.uplink_period_s - _EPS_S:
                return setpoint.a_v_mps2, setpoint.alpha_phi_radps2
            a_v, alpha = hold_command(np.asarray(w), p.uplink_period_s, p.alpha_phi_max_radps2)
            return float(a_v), float(alpha)
        return setpoint.a_v_mps2, _track_rate(setpoint.roll_rate_radps, w, p)
    bank = 0.0 if mode == Mode.FBWB else p.loiter_bank_rad
    rate = _clip(p.k_bank_hz * (bank - phi), p.w_max_radps)
    a_v = _clip(p.k_speed_hz * (p.v_cruise_mps - v), p.a_v_max_mps2)
    return a_v, _track_rate(rate, w, p)
