"""The ``px4`` personality: PX4 fixed-wing offboard as its docs and commander describe it.

* ``docs/en/flight_modes/offboard.md``: the companion must stream setpoints (> 2 Hz) before
  the switch; offboard is enabled only after the signal has been received for more than a
  second; the vehicle leaves offboard when the stream stops.
* ``src/modules/commander/Commander.cpp`` (offboard checks): the signal is lost once no
  setpoint arrived for ``COM_OF_LOSS_T`` (1 s); then ``COM_OBL_RC_ACT`` picks the mode:
  0 Position (default: wings level, course held, at ``FW_AIRSPD_TRIM``) or 5 Hold (loiter of
  ``NAV_LOITER_RAD`` round where the loss happened). It does not return to offboard when the
  stream resumes: the companion must ask again.
* ``src/modules/fw_att_control`` (``FixedwingAttitudeControl``): in offboard with
  ``ATTITUDE_IGNORE`` the body-rate setpoint goes straight to the rate controller (roll rate
  limited by ``FW_R_RMAX``) and ``thrust`` to the throttle; without it, the quaternion's roll
  goes through the attitude loop.
* Modes by ``MAV_CMD_DO_SET_MODE`` (param2 main mode, param3 sub mode): Position (3, the
  start mode here), Hold (4 / 3, AUTO_LOITER), Offboard (6). ``custom_mode`` carries the main
  mode in bits 16-23 and the sub mode in 24-31. Offboard without a signal is
  ``MAV_RESULT_TEMPORARILY_REJECTED``.

On an airframe with height (:meth:`Px4Personality.control_air`, ``swarm_sitl.autopilots.air``)
offboard with ``ATTITUDE_IGNORE`` flies the three body rates it receives through its rate
loop, sampled at the personality's loop rate (``LOOP_HZ``) and held between samples, as
``src/modules/fw_rate_control/FixedwingRateControl.cpp`` does with ``vehicle_rates_setpoint``:
roll rate to aileron, yaw rate to rudder, and the pitch rate to elevator through the pitch
attitude it integrates (the Euler pitch rate ``q cos(phi) - r sin(phi)`` of the body rates
received, within ``RATE_LEASH_RAD`` of the pitch flown, as a rate integrator's limit), and
``thrust`` to the motor. Nothing holds the height or the airspeed in this mode: a rate
setpoint without the turn's pitch rate lets the nose fall in every turn. Its rate
controller's gains are the airframe's servo gains scaled by ``1 / tc_scale`` (``FW_RR_FF``,
``FW_RR_P``, ``FW_RR_I`` slower or faster than tuned). Outside offboard (Position, Hold) it
flies its attitude loop (``FW_R_TC`` 0.4 s) wings level or on the loiter, with a TECS toward
the height and trim airspeed of the moment the mode began.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from follower_firmware.link import mavlink
from follower_firmware.surfaces import AirState, SurfaceGains
from swarm_sitl.autopilots.air import AirDemand, ServoLoops, Tecs, turn_rates
from swarm_sitl.autopilots.base import AirframeLimits, Personality, euler_roll_pitch

MAIN_POSCTL, MAIN_AUTO, MAIN_OFFBOARD, SUB_LOITER = 3, 4, 6, 3
POSCTL = MAIN_POSCTL << 16
HOLD = (MAIN_AUTO << 16) | (SUB_LOITER << 24)
OFFBOARD = MAIN_OFFBOARD << 16
MODES = {POSCTL: "POSCTL", HOLD: "HOLD", OFFBOARD: "OFFBOARD"}
COM_OF_LOSS_T_S = 1.0
SIGNAL_BEFORE_OFFBOARD_S = 1.0
"""the stream must have been arriving for more than this before offboard is enabled"""
STREAM_GAP_S = 0.5
"""a gap longer than this (under 2 Hz) starts the stream's age afresh"""
NAV_LOITER_RAD_M = 80.0
LOSS_ACTIONS = {0: POSCTL, 5: HOLD}
"""COM_OBL_RC_ACT values modelled: 0 Position, 5 Hold"""
RATE_LEASH_RAD = 0.15
"""how far the pitch integrated from the rate setpoints may run ahead of the pitch flown"""


def _us(elapsed_s: float) -> float:
    """Elapsed time on PX4's microsecond clock (``hrt_absolute_time``)."""
    return math.inf if not math.isfinite(elapsed_s) else round(elapsed_s * 1e6)


class Px4Personality(Personality):
    """PX4 fixed-wing in the air, starting in Position mode."""

    name = "px4"
    autopilot_type = mavlink.MAV_AUTOPILOT_PX4
    roll_tc_s = 0.4  # FW_R_TC

    def __init__(self, sysid: int, limits: AirframeLimits, start_xy: tuple[float, float],
                 com_obl_rc_act: int = 0, tc_scale: float = 1.0) -> None:
        super().__init__(sysid, limits, POSCTL, tc_scale)
        g = SurfaceGains()
        self.servo = ServoLoops(dataclasses.replace(
            g, roll_ff_per_radps=g.roll_ff_per_radps / tc_scale,
            roll_kp_per_radps=g.roll_kp_per_radps / tc_scale,
            roll_ki_per_rad=g.roll_ki_per_rad / tc_scale))
        self.tecs = Tecs()
        self.h_dem_m: float | None = None
        self.pitch_rate_sp_radps = 0.0
        self.yaw_rate_sp_radps = 0.0
        self.pitch_sp_rad = 0.0
        self.pitch_ref_rad: float | None = None
        """the pitch the rate loop integrates from the received rates (module doc)"""
        if com_obl_rc_act not in LOSS_ACTIONS:
            raise ValueError(f"COM_OBL_RC_ACT must be one of {sorted(LOSS_ACTIONS)} "
                             f"(Position, Hold), got {com_obl_rc_act}")
        self.loss_mode = LOSS_ACTIONS[com_obl_rc_act]
        self.last_setpoint_s = -math.inf
        self.stream_since_s = -math.inf
        self.rates_mode = True
        self.rate_sp_radps = 0.0
        self.roll_sp_rad = 0.0
        self.thrust_sp = 0.5
        self.loiter_centre: tuple[float, float] = start_xy
        self.losses: list[float] = []
        """times offboard was left for the loss action"""

    def entered(self, mode: int, now_s: float, state: np.ndarray) -> None:
        """Hold circles where the plane is when it starts; every mode starts its own height."""
        self.h_dem_m = None
        self.pitch_ref_rad = None
        if mode == HOLD:
            self.loiter_centre = (float(state[0]), float(state[1]))

    def signal_ok(self, now_s: float) -> bool:
        """Offboard is available: a stream for more than a second, none lost."""
        return not self.lost(now_s) and \
            _us(now_s - self.stream_since_s) > SIGNAL_BEFORE_OFFBOARD_S * 1e6

    def lost(self, now_s: float) -> bool:
        """No setpoint for more than COM_OF_LOSS_T."""
        return _us(now_s - self.last_setpoint_s) > COM_OF_LOSS_T_S * 1e6

    def command(self, msg: mavlink.MAVLink_message, now_s: float, state: np.ndarray) -> int:
        """DO_SET_MODE (module doc); other commands are unsupported."""
        if msg.get_type() == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            return self._set_mode_cmd(msg, now_s, state)
        return int(mavlink.MAV_RESULT_UNSUPPORTED)

    def setpoint(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        """SET_ATTITUDE_TARGET in any mode: it is the offboard signal, flown in offboard."""
        if _us(now_s - self.last_setpoint_s) > STREAM_GAP_S * 1e6:
            self.stream_since_s = now_s
        self.last_setpoint_s = now_s
        self.rates_mode = bool(msg.type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
        if self.rates_mode:
            self.rate_sp_radps = float(msg.body_roll_rate)
            self.pitch_rate_sp_radps = float(msg.body_pitch_rate)
            self.yaw_rate_sp_radps = float(msg.body_yaw_rate)
        else:
            self.roll_sp_rad, self.pitch_sp_rad = euler_roll_pitch(msg.q)
        if not msg.type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            self.thrust_sp = float(msg.thrust)

    def _set_mode_cmd(self, msg: mavlink.MAVLink_message, now_s: float, state: np.ndarray
                      ) -> int:
        if not int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return int(mavlink.MAV_RESULT_DENIED)
        main, sub = int(msg.param2), int(msg.param3)
        mode = (main << 16) | ((sub << 24) if main == MAIN_AUTO else 0)
        if mode not in MODES:
            return int(mavlink.MAV_RESULT_DENIED)
        if mode == OFFBOARD and not self.signal_ok(now_s):
            return int(mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
        self.set_mode(mode, now_s, state)
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def control(self, now_s: float, state: np.ndarray) -> tuple[float, float]:
        """The commander's loss check, then the mode's rate or attitude loop and throttle."""
        if self.mode == OFFBOARD and self.lost(now_s):
            self.losses.append(now_s)
            self.set_mode(self.loss_mode, now_s, state)
        if self.mode == OFFBOARD:
            alpha = self.rate_loop(self.rate_sp_radps, state) if self.rates_mode \
                else self.roll_loop(self.roll_sp_rad, state)
            return self.throttle_accel(self.thrust_sp), alpha
        roll = self.loiter_roll(self.loiter_centre, NAV_LOITER_RAD_M, state) \
            if self.mode == HOLD else 0.0
        return self.speed_hold(self.limits.v_cruise_mps, state), self.roll_loop(roll, state)

    def control_air(self, now_s: float, state: np.ndarray, air: AirState, dt_s: float
                    ) -> AirDemand:
        """One loop step on an airframe with height (module doc)."""
        if self.mode == OFFBOARD and self.lost(now_s):
            self.losses.append(now_s)
            self.set_mode(self.loss_mode, now_s, state)
        lim = self.limits.flight
        q_turn, r_turn = turn_rates(air)
        if self.mode == OFFBOARD and self.rates_mode:
            if self.pitch_ref_rad is None:
                self.pitch_ref_rad = air.theta_rad
            q, r = self.pitch_rate_sp_radps, self.yaw_rate_sp_radps
            theta_dot = q * math.cos(air.phi_rad) - r * math.sin(air.phi_rad)
            ref = self.pitch_ref_rad + theta_dot * dt_s
            self.pitch_ref_rad = min(max(ref, air.theta_rad - RATE_LEASH_RAD),
                                     air.theta_rad + RATE_LEASH_RAD)
            p = min(max(self.rate_sp_radps, -lim.w_max_radps), lim.w_max_radps)
            return AirDemand(p, self.pitch_ref_rad, q, r,
                             min(max(self.thrust_sp, 0.0), 1.0))
        if self.mode == OFFBOARD:
            roll, pitch, thr = self.roll_sp_rad, self.pitch_sp_rad, self.thrust_sp
        else:
            roll = self.loiter_roll(self.loiter_centre, NAV_LOITER_RAD_M, state) \
                if self.mode == HOLD else 0.0
            if self.h_dem_m is None:
                self.h_dem_m = air.alt_m
            tecs = self.tecs.update(self.h_dem_m, self.limits.v_cruise_mps, air, dt_s)
            pitch, thr = tecs.pitch_rad, tecs.throttle
        roll = min(max(roll, -lim.phi_max_rad), lim.phi_max_rad)
        p = min(max((roll - air.phi_rad) / self.roll_tc_s, -lim.w_max_radps), lim.w_max_radps)
        return AirDemand(p, pitch, q_turn, r_turn, min(max(thr, 0.0), 1.0))
