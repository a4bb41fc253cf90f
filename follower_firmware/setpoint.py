"""The inner loop: from the latest valid setpoint (or the failsafe mode) to the vehicle command.

Command = (a_v_mps2, alpha_phi_radps2), both clipped to their limits.

* GUIDED, exact setpoint, within ``uplink_period_s`` of its arrival: steer to the setpoint's
  targets, the speed and roll rate the leader wants at the end of that period
  (:func:`steer`: the acceleration that gets there in the time left, recomputed at every
  update, never aiming sooner than ``steer_floor_s``). When the leader's estimate of this
  vehicle was right, that is exactly the acceleration it commanded (so a lockstep follower
  flies the env's action); when it was not (a lost or late state, a lost setpoint), the
  vehicle still ends the period where the leader wants it instead of carrying the error on.
  A setpoint without a speed target keeps its exact a_v.
* GUIDED, exact setpoint older than that (the next one was lost or is late): wings level at
  the speed held, :func:`level_command` (FBWB's roll law with ``a_v = 0``; the env and the
  leader's prediction fly the same).
* GUIDED, a setpoint with only roll rate and thrust: keep its a_v and track its roll rate,
  ``alpha = k_rate_hz * (roll_rate - w)``.
* GUIDED before any setpoint (a follower that has never heard its leader, which enters no
  failsafe: ``follower_firmware.failsafe``): :func:`level_command`, wings level at the speed
  held, for as long as it lasts, as the env flies a follower no setpoint has reached.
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


def _bound(value: np.ndarray, limit: float) -> np.ndarray:
    """``np.clip(value, -limit, limit)``'s arithmetic (NaN stays NaN) without its argument
    handling, which costs more than the arithmetic on the env's and prediction's arrays."""
    out: np.ndarray = np.minimum(np.maximum(value, -limit), limit)
    return out


def _pair(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """``np.stack([first, second], axis=-1)``, written into one array (the same values)."""
    out = np.empty((*np.broadcast_shapes(np.shape(first), np.shape(second)), 2),
                   dtype=np.result_type(first, second))
    out[..., 0], out[..., 1] = first, second
    return out


def _track_rate(rate_radps: float, w_radps: float, p: FirmwareParams) -> float:
    return _clip(p.k_rate_hz * (rate_radps - w_radps), p.alpha_phi_max_radps2)


def end_targets(v_mps: np.ndarray, w_radps: np.ndarray, action: np.ndarray, period_s: float,
                v_min_mps: float, v_max_mps: float, w_max_radps: float) -> np.ndarray:
    """The targets ``(..., 2)`` = ``(v_end_mps, w_end_radps)`` a setpoint carries: where one
    period of ``action`` ``(..., 2)`` takes a vehicle the leader believes at ``(v, w)``,
    within the model's limits."""
    a = np.asarray(action, dtype=float)
    # minimum(maximum()) is np.clip's arithmetic without its argument handling, which is
    # most of the cost for the leader's six vehicles
    v_end = np.minimum(np.maximum(np.asarray(v_mps) + a[..., 0] * period_s, v_min_mps),
                       v_max_mps)
    w_end = np.minimum(np.maximum(np.asarray(w_radps) + a[..., 1] * period_s, -w_max_radps),
                       w_max_radps)
    out = np.empty((*np.broadcast_shapes(v_end.shape, w_end.shape), 2))
    out[..., 0], out[..., 1] = v_end, w_end
    return out


def steer(v_mps: np.ndarray, w_radps: np.ndarray, targets: np.ndarray, time_left_s: np.ndarray,
          floor_s: float, a_v_max_mps2: float, alpha_max_radps2: float) -> np.ndarray:
    """Accelerations ``(..., 2)`` that bring ``(v, w)`` to ``targets`` ``(..., 2)`` in the time
    left (at least ``floor_s``, the inner loop's step, so the last step does not overshoot)."""
    t = np.maximum(np.asarray(time_left_s, dtype=float), floor_s)
    a_v = _bound((targets[..., 0] - v_mps) / t, a_v_max_mps2)
    alpha = _bound((targets[..., 1] - w_radps) / t, alpha_max_radps2)
    return _pair(a_v, alpha)


def _roll_to(bank_rad: float | np.ndarray, phi_rad: np.ndarray, w_radps: np.ndarray,
             k_bank_hz: float, k_rate_hz: float, w_max_radps: float,
             alpha_max_radps2: float) -> np.ndarray:
    """FBWB's and CIRCLE's roll law: a roll-rate target ``k_bank_hz * (bank - phi)`` (within
    +-w_max) tracked at ``k_rate_hz``; the roll acceleration."""
    rate = _bound(k_bank_hz * (bank_rad - np.asarray(phi_rad)), w_max_radps)
    return _bound(k_rate_hz * (rate - np.asarray(w_radps)), alpha_max_radps2)


def _cruise(v_mps: np.ndarray, p: FirmwareParams) -> np.ndarray:
    """The failsafe's speed law: acceleration toward cruise speed."""
    a_v: np.ndarray = np.clip(p.k_speed_hz * (p.v_cruise_mps - np.asarray(v_mps)),
                              -p.a_v_max_mps2, p.a_v_max_mps2)
    return a_v


def level_command(phi_rad: np.ndarray, w_radps: np.ndarray, k_bank_hz: float, k_rate_hz: float,
                  w_max_radps: float, alpha_max_radps2: float) -> np.ndarray:
    """What a follower flies without a fresh exact setpoint: ``(..., 2)``, speed held
    (``a_v = 0``) and the wings brought level by FBWB's roll law. Holding the bank instead
    (the earlier rule) left a vehicle turning through every lost setpoint; at 10 % loss that
    cost the slot controller a quarter of its flights. The env, the firmware
    (:func:`inner_loop`) and the leader's prediction all use it."""
    alpha = _roll_to(0.0, phi_rad, w_radps, k_bank_hz, k_rate_hz, w_max_radps,
                     alpha_max_radps2)
    return _pair(np.zeros_like(alpha), alpha)


def failsafe_law(bank_rad: float | np.ndarray, phi_rad: np.ndarray, v_mps: np.ndarray,
                 w_radps: np.ndarray, p: FirmwareParams) -> np.ndarray:
    """FBWB's and CIRCLE's command ``(..., 2)``: roll to ``bank_rad``, speed to cruise."""
    alpha = _roll_to(bank_rad, phi_rad, w_radps, p.k_bank_hz, p.k_rate_hz, p.w_max_radps,
                     p.alpha_phi_max_radps2)
    return np.stack([_cruise(v_mps, p) * np.ones_like(alpha), alpha], axis=-1)


def fallback_command(silent_s: np.ndarray, phi_rad: np.ndarray, v_mps: np.ndarray,
                     w_radps: np.ndarray, p: FirmwareParams) -> np.ndarray:
    """What a vehicle flies ``silent_s`` after its last setpoint arrived, once that one's
    period is over: wings level at the speed held, then FBWB from ``fs_short_s`` and CIRCLE
    from ``fs_long_s`` (the failsafe timeline, ``follower_firmware.failsafe``). The env
    flies it for every follower without a fresh setpoint, as the firmware does."""
    silent = np.asarray(silent_s)
    bank = np.where(silent >= p.fs_long_s, p.loiter_bank_rad, 0.0)
    alpha = _roll_to(bank, phi_rad, w_radps, p.k_bank_hz, p.k_rate_hz, p.w_max_radps,
                     p.alpha_phi_max_radps2)
    a_v = np.where(silent >= p.fs_short_s, _cruise(v_mps, p), 0.0)
    return np.stack([a_v, alpha], axis=-1)


def inner_loop(mode: Mode, setpoint: Setpoint | None, setpoint_s: float, now_s: float,
               state: np.ndarray, params: FirmwareParams) -> tuple[float, float]:
    """(a_v_mps2, alpha_phi_radps2) for the vehicle at ``now_s`` (rules in the module doc)."""
    phi, v, w = float(state[3]), float(state[4]), float(state[5])
    p = params
    if mode == Mode.GUIDED:
        left = setpoint_s + p.uplink_period_s - now_s
        if setpoint is None or (setpoint.alpha_phi_radps2 is not None and left <= _EPS_S):
            a_v, alpha = level_command(np.asarray(phi), np.asarray(w), p.k_bank_hz,
                                       p.k_rate_hz, p.w_max_radps, p.alpha_phi_max_radps2)
            return float(a_v), float(alpha)
        if setpoint.alpha_phi_radps2 is not None:
            v_end = v if setpoint.v_end_mps is None else setpoint.v_end_mps
            a_v, alpha = steer(np.asarray(v), np.asarray(w),
                               np.array([v_end, setpoint.roll_rate_radps]), np.asarray(left),
                               p.steer_floor_s, p.a_v_max_mps2, p.alpha_phi_max_radps2)
            return (setpoint.a_v_mps2 if setpoint.v_end_mps is None else float(a_v)), float(alpha)
        return setpoint.a_v_mps2, _track_rate(setpoint.roll_rate_radps, w, p)
    bank = 0.0 if mode == Mode.FBWB else p.loiter_bank_rad
    a_v, alpha = failsafe_law(bank, np.asarray(phi), np.asarray(v), np.asarray(w), p)
    return float(a_v), float(alpha)
