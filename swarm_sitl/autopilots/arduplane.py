"""The ``arduplane`` personality: ArduPlane's GUIDED attitude path as its source has it.

* ``ArduPlane/GCS_Mavlink.cpp``, ``GCS_MAVLINK_Plane::handle_set_attitude_target``: only
  in GUIDED; the inverted ``type_mask`` picks the fields: the quaternion's Euler roll when
  the attitude or the roll-rate bit is used, its pitch likewise, ``thrust * 100`` as the
  throttle percentage unless the throttle bit is set. Each stamped with its arrival time.
* ``ArduPlane/mode_guided.cpp``, ``ModeGuided::update``: a forced roll (clamped to
  ``LIM_ROLL_CD``), pitch and throttle each hold while younger than 3000 ms; past that GUIDED
  flies its own navigation: a loiter of ``WP_LOITER_RAD`` round ``guided_WP_loc``, which
  ``ModeGuided::_enter`` set to where the plane was, at its airspeed target.
* ``GCS_MAVLINK_Plane::handle_command_int_guided_slew_commands``,
  ``MAV_CMD_GUIDED_CHANGE_SPEED``: GUIDED only (``FAILED``), airspeed only (``DENIED``),
  within ``ARSPD_FBW_MIN..MAX`` (``DENIED``); sets the airspeed target.
* Modes by ``MAV_CMD_DO_SET_MODE`` with custom mode: FBWA 5, CRUISE 7 (wings level at the
  cruise airspeed; the start mode here), LOITER 12, GUIDED 15.
* The GCS failsafe (``FS_GCS_ENABL``) is off by default, as in ArduPlane, and not modelled;
  its ``FS_LONG_TIMEOUT`` (5 s) would count ground-station heartbeats, not the companion's.

On the planar model the attitude loop is the one of :mod:`swarm_sitl.autopilots.base` with
``RLL2SRV_TCONST`` 0.5 s; ``LIM_ROLL_CD`` is the airframe's bank limit. On an airframe with
height (:meth:`ArduPlanePersonality.control_air`, ``swarm_sitl.autopilots.air``) it flies
what ``ModeGuided::update`` picks: the roll rate ``(nav_roll - phi) / RLL2SRV_TCONST``
(``libraries/APM_Control/AP_RollController.cpp``: the angle error over the time constant
is the rate demand); as pitch the forced pitch while it holds, else TECS's pitch demand;
as throttle the forced throttle while it holds, else TECS's; TECS toward the height the
mode was entered at (``guided_WP_loc``'s altitude in GUIDED) and the airspeed target. The
pitch controller adds the turn's body pitch rate (``AP_PitchController.cpp``'s
coordination offset) and the yaw damper holds the turn's body yaw rate.
"""

from __future__ import annotations

import math

import numpy as np

from follower_firmware.link import mavlink
from follower_firmware.surfaces import AirState
from swarm_sitl.autopilots.air import AirDemand, Tecs, TecsParams, turn_rates
from swarm_sitl.autopilots.base import AirframeLimits, Personality, euler_roll_pitch

FBWA, CRUISE, LOITER, GUIDED = 5, 7, 12, 15
MODES = {FBWA: "FBWA", CRUISE: "CRUISE", LOITER: "LOITER", GUIDED: "GUIDED"}
GUIDED_HOLD_MS = 3000
"""ModeGuided::update's hard-coded hold, compared in whole milliseconds as ArduPlane does"""
GUIDED_HOLD_S = GUIDED_HOLD_MS / 1000
WP_LOITER_RAD_M = 60.0
_ROLL_BITS, _PITCH_BITS, _ALL_ANGLES, _THROTTLE_BIT = 0b10000001, 0b10000010, 0b10000000, 0x40


def _ms(elapsed_s: float) -> float:
    """Elapsed time on ArduPlane's millisecond clock (``millis()``)."""
    return math.inf if not math.isfinite(elapsed_s) else round(elapsed_s * 1000)


class ArduPlanePersonality(Personality):
    """ArduPlane in the air, starting in CRUISE."""

    name = "arduplane"
    autopilot_type = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    def __init__(self, sysid: int, limits: AirframeLimits, start_xy: tuple[float, float],
                 tc_scale: float = 1.0, tecs: TecsParams | None = None) -> None:
        super().__init__(sysid, limits, CRUISE, tc_scale)
        self.tecs = Tecs(tecs)
        self.h_dem_m: float | None = None
        """TECS's height demand: where the current mode was entered (None: not yet known)"""
        self.lim_roll_cd = math.degrees(limits.flight.phi_max_rad) * 100
        self.forced_roll_rad = 0.0
        self.forced_pitch_rad = 0.0
        self.forced_throttle_pct = 0.0
        self.forced_roll_s = -math.inf
        self.forced_pitch_s = -math.inf
        self.forced_throttle_s = -math.inf
        self.guided_wp: tuple[float, float] = start_xy
        self.loiter_centre: tuple[float, float] = start_xy
        self.target_airspeed_mps = limits.v_cruise_mps

    def entered(self, mode: int, now_s: float, state: np.ndarray) -> None:
        """GUIDED and LOITER circle where the plane is when they start."""
        here = (float(state[0]), float(state[1]))
        self.h_dem_m = None  # the next loop step takes the height flown now
        if mode == GUIDED:
            self.guided_wp = here
        elif mode == LOITER:
            self.loiter_centre = here

    def command(self, msg: mavlink.MAVLink_message, now_s: float, state: np.ndarray) -> int:
        """DO_SET_MODE and (in COMMAND_INT) GUIDED_CHANGE_SPEED, as the module doc."""
        if msg.get_type() == "COMMAND_LONG" and msg.command == mavlink.MAV_CMD_DO_SET_MODE:
            return self._set_mode_cmd(msg, now_s, state)
        if msg.get_type() == "COMMAND_INT" and \
                msg.command == mavlink.MAV_CMD_GUIDED_CHANGE_SPEED:
            return self._change_speed(msg)
        return int(mavlink.MAV_RESULT_UNSUPPORTED)

    def setpoint(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        """SET_ATTITUDE_TARGET: GUIDED only, fields by the inverted type_mask."""
        if self.mode != GUIDED:
            self.ignored += 1  # "don't screw up failsafes": external control in GUIDED only
            return
        used = msg.type_mask ^ 0xFF
        angles = used & 0b10000111
        roll, pitch = euler_roll_pitch(msg.q)
        if angles & _ROLL_BITS or angles == _ALL_ANGLES:
            self.forced_roll_rad, self.forced_roll_s = roll, now_s
        if angles & _PITCH_BITS or angles == _ALL_ANGLES:
            self.forced_pitch_rad, self.forced_pitch_s = pitch, now_s
        if used & _THROTTLE_BIT:
            self.forced_throttle_pct, self.forced_throttle_s = float(msg.thrust) * 100, now_s

    def _set_mode_cmd(self, msg: mavlink.MAVLink_message, now_s: float, state: np.ndarray
                      ) -> int:
        if not int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED \
                or int(msg.param2) not in MODES:
            return int(mavlink.MAV_RESULT_DENIED)
        self.set_mode(int(msg.param2), now_s, state)
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def _change_speed(self, msg: mavlink.MAVLink_message) -> int:
        if self.mode != GUIDED:
            return int(mavlink.MAV_RESULT_FAILED)
        if int(msg.param1) != mavlink.SPEED_TYPE_AIRSPEED:
            return int(mavlink.MAV_RESULT_DENIED)
        if not self.limits.flight.v_min_mps <= msg.param2 <= self.limits.flight.v_max_mps:
            return int(mavlink.MAV_RESULT_DENIED)
        self.target_airspeed_mps = float(msg.param2)
        return int(mavlink.MAV_RESULT_ACCEPTED)

    # ------------------------------------------------------------------ loops
    def roll_held(self, now_s: float) -> bool:
        """Whether GUIDED still flies the forced roll (younger than 3000 ms)."""
        return self.mode == GUIDED and _ms(now_s - self.forced_roll_s) < GUIDED_HOLD_MS

    def pitch_held(self, now_s: float) -> bool:
        """Whether GUIDED still flies the forced pitch (younger than 3000 ms)."""
        return self.mode == GUIDED and _ms(now_s - self.forced_pitch_s) < GUIDED_HOLD_MS

    def throttle_held(self, now_s: float) -> bool:
        """Whether GUIDED still flies the forced throttle (younger than 3000 ms)."""
        return self.mode == GUIDED and _ms(now_s - self.forced_throttle_s) < GUIDED_HOLD_MS

    def nav_roll(self, now_s: float, state: np.ndarray) -> float:
        """The navigation roll (rad) this mode flies now, within LIM_ROLL_CD."""
        lim = math.radians(self.lim_roll_cd / 100)
        if self.roll_held(now_s):
            roll = self.forced_roll_rad
        elif self.mode == GUIDED:
            roll = self.loiter_roll(self.guided_wp, WP_LOITER_RAD_M, state)
        elif self.mode == LOITER:
            roll = self.loiter_roll(self.loiter_centre, WP_LOITER_RAD_M, state)
        else:
            roll = 0.0
        return min(max(roll, -lim), lim)

    def control(self, now_s: float, state: np.ndarray) -> tuple[float, float]:
        """The attitude loop on the navigation roll; forced throttle or the speed hold."""
        alpha = self.roll_loop(self.nav_roll(now_s, state), state)
        if self.throttle_held(now_s):
            a_v = self.throttle_accel(self.forced_throttle_pct / 100)
        else:
            speed = self.target_airspeed_mps if self.mode == GUIDED else \
                self.limits.v_cruise_mps
            a_v = self.speed_hold(speed, state)
        return a_v, alpha

    def control_air(self, now_s: float, state: np.ndarray, air: AirState, dt_s: float
                    ) -> AirDemand:
        """One loop step on an airframe with height (module doc)."""
        lim = self.limits.flight
        roll_err = self.nav_roll(now_s, state) - air.phi_rad
        p = min(max(roll_err / self.roll_tc_s, -lim.w_max_radps), lim.w_max_radps)
        if self.h_dem_m is None:
            self.h_dem_m = air.alt_m
        speed = self.target_airspeed_mps if self.mode == GUIDED else self.limits.v_cruise_mps
        tecs = self.tecs.update(self.h_dem_m, speed, air, dt_s)
        tp = self.tecs.p
        pitch = min(max(self.forced_pitch_rad, tp.pitch_min_rad), tp.pitch_max_rad) \
            if self.pitch_held(now_s) else tecs.pitch_rad
        throttle = self.forced_throttle_pct / 100 if self.throttle_held(now_s) \
            else tecs.throttle
        q_turn, r_turn = turn_rates(air)
        return AirDemand(p, pitch, q_turn, r_turn, throttle)
