"""The ``arduplane`` adapter: GUIDED mode, roll angle only, speed by GUIDED_CHANGE_SPEED.

What ArduPlane does with it (``ArduPlane/GCS_Mavlink.cpp``,
``GCS_MAVLINK_Plane::handle_set_attitude_target`` and
``handle_command_int_guided_slew_commands``; ``ArduPlane/mode_guided.cpp``,
``ModeGuided::update``):

* ``SET_ATTITUDE_TARGET`` is taken only in GUIDED. ``type_mask`` is inverted (bits set
  = fields used); the angle bits ``used & 0b10000111`` pick what is forced, from the
  quaternion's Euler angles: roll when the attitude bit or the roll-rate bit is used, pitch
  when the attitude bit or the pitch-rate bit is (so all three whenever the attitude is
  used); the throttle (``thrust * 100``) unless ``THROTTLE_IGNORE`` is set.
  ``ModeGuided::update`` then flies each forced value for 3000 ms after the last message,
  in place of its own: a forced roll instead of the loiter's, a forced pitch instead of
  ``calc_nav_pitch`` (TECS's pitch demand), a forced throttle instead of ``calc_throttle``
  (TECS's throttle demand).
* So the body-rate mask 7 forces roll, pitch (0 here) *and* throttle: re-sent every 0.1 s,
  TECS never flies and the plane holds 0 deg pitch, below its trim angle of attack, and
  sinks. The roll-only mask ``ATTITUDE_IGNORE | PITCH_RATE_IGNORE | YAW_RATE_IGNORE |
  THROTTLE_IGNORE`` (128 + 4 + 2 + 64 = 198) leaves ``used & 0b10000111 = 0b00000001``:
  roll alone is forced, height and airspeed stay with TECS.
* ``MAV_CMD_GUIDED_CHANGE_SPEED`` (43000) goes in ``COMMAND_INT``, GUIDED only
  (``MAV_RESULT_FAILED`` otherwise), ``param1 = SPEED_TYPE_AIRSPEED``, ``param2`` the
  airspeed (denied outside ARSPD_FBW_MIN..MAX), ``param3`` the acceleration for the change.

So this adapter asks for GUIDED (``MAV_CMD_DO_SET_MODE``, custom mode 15) and sends nothing
else until the autopilot reports it; then every ``period_s`` (0.1 s, well inside the 3 s
hold) one ``SET_ATTITUDE_TARGET``:

    type_mask = ATTITUDE_IGNORE | THROTTLE_IGNORE | BODY_PITCH_RATE_IGNORE
                | BODY_YAW_RATE_IGNORE                                    (= 198)
    q         = quaternion(roll = roll_cmd, pitch = 0, yaw = 0)   (only its roll is read)
    roll_cmd  = clip(phi_m + roll_tc_s * (w_m + alpha_phi * rate_tc_s), ±phi_max)
    rates, thrust = 0                             (not read)

with ``(phi_m, w_m)`` the roll reference (``follower_firmware.autopilot.base``) half a
period ahead, the middle of the time the target is held. ArduPlane's roll controller
(``libraries/APM_Control/AP_RollController.cpp``) turns a roll error into a rate demand
``error / RLL2SRV_TCONST``; the target leads the reference by ``roll_tc_s`` times its rate
(plus what the rate loop's lag ``rate_tc_s`` needs for the acceleration), so the rate
demanded where the aircraft is on the reference is the reference's own rate, and any
drift off it is closed over ``roll_tc_s``.
``roll_tc_s`` and ``rate_tc_s`` are not taken on trust: they are the prior of the roll
response the adapter identifies from the reports (``follower_firmware.autopilot.identify``:
over each hold the roll rate answers the roll error the target left, ``roll_cmd - phi``,
with ``1 / TCONST`` through the rate loop's lag), and the lead uses the estimate's time
constant ``1 / gain`` and lag in their place, so an autopilot tuned slower or faster than
assumed is still asked for the reference's rate.
Speed: TECS flies the airspeed target at the height GUIDED was entered at
(``guided_WP_loc``'s altitude), closing an airspeed error over ``TECS_TIME_CONST``; the
firmware's acceleration reaches the aircraft only through that target. So the target leads
the airspeed reference (``follower_firmware.autopilot.base``) as the roll leads the bank,
``v_ref + a_v * speed_tc_s`` (2.5 s: throttle and pitch each close the kinetic-energy error
over TECS_TIME_CONST, 5 s by default) within the airspeed envelope, and goes out as
``GUIDED_CHANGE_SPEED`` when it moved by ``speed_step_mps`` or ``speed_resend_s`` passed,
so a lapsed hold loiters at the last speed.
"""

from __future__ import annotations

import math

import numpy as np

from follower_firmware.autopilot.base import AUTOPILOT_COMPID, Adapter, AdapterConfig, Due
from follower_firmware.autopilot.identify import RollResponse
from follower_firmware.link import mavlink
from follower_firmware.params import FirmwareParams

GUIDED = 15
"""ArduPlane's ``Mode::Number::GUIDED``"""
TYPE_MASK = (mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
             | mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
             | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
             | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
"""198: roll forced, pitch and throttle left to TECS (module doc)"""


class ArduPlaneAdapter(Adapter):
    """Companion side of ArduPlane GUIDED attitude control."""

    name = "arduplane"
    wanted_mode = (GUIDED, 0)

    def __init__(self, sysid: int, params: FirmwareParams, cfg: AdapterConfig) -> None:
        super().__init__(sysid, params, cfg)
        self._stream = Due()
        self._speed_due = Due()
        self._speed_sent: float | None = None
        a0 = math.exp(-cfg.period_s / cfg.rate_tc_s)
        self.response = RollResponse(a0, (1 - a0) / cfg.roll_tc_s)
        """the roll response identified online (module doc)"""
        self._sent: tuple[float, float, float, float] | None = None
        """(time, phi, w, roll_cmd) of the last target sent: the hold to learn from"""

    def mode_code(self) -> int:
        """GUIDED's custom_mode."""
        return GUIDED

    def _step(self, now_s: float, command: tuple[float, float], state: np.ndarray
              ) -> list[mavlink.MAVLink_message]:
        if not self.in_wanted_mode():
            self._speed_sent = None  # a new GUIDED session starts at the autopilot's own speed
            return self._mode_request_msg(now_s)
        out: list[mavlink.MAVLink_message] = []
        if self._stream(now_s, self.cfg.period_s):
            self._learn(now_s, state)
            out.append(self.attitude_target(now_s, command, state))
        speed = self.speed_target(command, state)
        if self._speed_sent is None or abs(speed - self._speed_sent) >= self.cfg.speed_step_mps \
                or now_s - self._speed_due.last_s >= self.cfg.speed_resend_s:
            self._speed_due.last_s = now_s
            self._speed_sent = speed
            out.append(self.change_speed(speed))
        return out

    def _learn(self, now_s: float, state: np.ndarray) -> None:
        """Fold the hold that just ended into the roll response, if it was a nominal one."""
        if self._sent is None:
            return
        t0, phi0, w0, roll_cmd = self._sent
        if abs(now_s - t0 - self.cfg.period_s) > 0.1 * self.cfg.period_s:
            return
        phi1 = float(state[3])
        self.response.update(w0, roll_cmd - 0.5 * (phi0 + phi1), float(state[5]))

    @property
    def roll_tc_s(self) -> float:
        """The roll time constant (s) the lead uses: the identified ``1 / gain``."""
        return 1.0 / self.response.gain

    @property
    def rate_tc_s(self) -> float:
        """The rate loop's lag (s) the lead uses: the identified one."""
        return self.response.lag_s(self.cfg.period_s)

    def roll_command(self, command: tuple[float, float], state: np.ndarray) -> float:
        """The roll angle (rad) to ask for (the module doc's ``roll_cmd``)."""
        phi_m, w_m = self.reference_ahead(command, self.cfg.period_s / 2)
        roll = phi_m + self.roll_tc_s * (w_m + command[1] * self.rate_tc_s)
        return min(max(roll, -self.params.phi_max_rad), self.params.phi_max_rad)

    def speed_target(self, command: tuple[float, float], state: np.ndarray) -> float:
        """The airspeed (m/s) for GUIDED_CHANGE_SPEED, within the autopilot's envelope."""
        v_ref = float(state[4]) if self.v_ref is None else self.v_ref
        speed = v_ref + command[0] * self.cfg.speed_tc_s
        return min(max(speed, self.cfg.v_min_mps), self.cfg.v_max_mps)

    def attitude_target(self, now_s: float, command: tuple[float, float], state: np.ndarray
                        ) -> mavlink.MAVLink_set_attitude_target_message:
        """The SET_ATTITUDE_TARGET of the module doc (remembered as the hold to learn from)."""
        roll_cmd = self.roll_command(command, state)
        self._sent = (now_s, float(state[3]), float(state[5]), roll_cmd)
        half = roll_cmd / 2
        return mavlink.MAVLink_set_attitude_target_message(
            time_boot_ms=int(round(now_s * 1000)) & 0xFFFFFFFF, target_system=self.sysid,
            target_component=AUTOPILOT_COMPID, type_mask=TYPE_MASK,
            q=[math.cos(half), math.sin(half), 0.0, 0.0], body_roll_rate=0.0,
            body_pitch_rate=0.0, body_yaw_rate=0.0, thrust=0.0)

    def change_speed(self, speed_mps: float) -> mavlink.MAVLink_command_int_message:
        """MAV_CMD_GUIDED_CHANGE_SPEED to ``speed_mps`` at up to a_v_max."""
        return mavlink.MAVLink_command_int_message(
            target_system=self.sysid, target_component=AUTOPILOT_COMPID, frame=0,
            command=mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, current=0, autocontinue=0,
            param1=float(mavlink.SPEED_TYPE_AIRSPEED), param2=float(speed_mps),
            param3=float(self.params.a_v_max_mps2), param4=0.0, x=0, y=0, z=0.0)
