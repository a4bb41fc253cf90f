"""The ``px4`` adapter: offboard body rates + thrust, streamed before the switch.

What PX4 does with it (``docs/en/flight_modes/offboard.md``;
``src/modules/commander/Commander.cpp``, the offboard checks and ``COM_OF_LOSS_T`` /
``COM_OBL_RC_ACT``; ``src/modules/fw_att_control`` / ``FixedwingAttitudeControl``, the rate
setpoint in offboard): a fixed-wing in offboard flies ``SET_ATTITUDE_TARGET`` as attitude +
thrust or, with ``ATTITUDE_IGNORE`` set, body rates + thrust. Offboard is entered only while
a setpoint stream of at least 2 Hz has been arriving for more than a second; when the stream
stops for ``COM_OF_LOSS_T`` (1 s) the commander leaves offboard for ``COM_OBL_RC_ACT``.

So this adapter streams from its first step, every ``period_s`` (0.1 s: 10 Hz), in any mode:

    type_mask       = ATTITUDE_IGNORE  (= 128: rates and thrust used)
    body_roll_rate  = clip(w + alpha_phi * T / (1 - exp(-T / rate_tc_s)), ±w_max), T = period_s
    body_pitch_rate = 0, body_yaw_rate = (g / v) tan(phi)  (the coordinated turn's)
    thrust          = 0.5 + a_v / (2 a_v_max)
    q               = (1, 0, 0, 0)  (ignored)

and asks for offboard (``MAV_CMD_DO_SET_MODE``, main mode 6) once it has streamed for
``stream_before_switch_s`` (1.2 s), again each ``mode_retry_s`` while the autopilot reports
another mode (after a loss action PX4 does not return to offboard by itself).
"""

from __future__ import annotations

import math

import numpy as np

from follower_firmware.autopilot.base import AUTOPILOT_COMPID, Adapter, AdapterConfig, Due
from follower_firmware.link import mavlink
from follower_firmware.messages import thrust_of
from follower_firmware.params import FirmwareParams
from follower_firmware.swarm import yaw_rate_ned_radps

MAIN_OFFBOARD = 6
"""``PX4_CUSTOM_MAIN_MODE_OFFBOARD``"""
OFFBOARD_CODE = MAIN_OFFBOARD << 16
"""HEARTBEAT.custom_mode of offboard (main mode in bits 16-23, sub mode in 24-31)"""
TYPE_MASK = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


class Px4Adapter(Adapter):
    """Companion side of PX4 fixed-wing offboard rate control."""

    name = "px4"
    wanted_mode = (MAIN_OFFBOARD, 0)

    def __init__(self, sysid: int, params: FirmwareParams, cfg: AdapterConfig) -> None:
        super().__init__(sysid, params, cfg)
        self._stream = Due()
        self._stream_since_s: float | None = None
        hold_s = cfg.period_s
        self._held_gain_s = hold_s / -math.expm1(-hold_s / cfg.rate_tc_s)
        """rate error per roll acceleration for a setpoint held one stream period: PX4's
        first-order rate loop closes ``1 - exp(-period / tc)`` of the error in that time
        (63 % at 10 Hz and 0.1 s), so the instantaneous ``tc`` fell a third short each
        period, a lag the leader's prediction does not fly, which grew into a roll
        oscillation that broke the formation on every seed"""

    def mode_code(self) -> int:
        """Offboard's custom_mode."""
        return OFFBOARD_CODE

    def _step(self, now_s: float, command: tuple[float, float], state: np.ndarray
              ) -> list[mavlink.MAVLink_message]:
        out: list[mavlink.MAVLink_message] = []
        if self._stream(now_s, self.cfg.period_s):
            if self._stream_since_s is None:
                self._stream_since_s = now_s
            out.append(self.rates_target(now_s, command, state))
        streamed_s = 0.0 if self._stream_since_s is None else now_s - self._stream_since_s
        if not self.in_wanted_mode() and streamed_s >= self.cfg.stream_before_switch_s:
            out.extend(self._mode_request_msg(now_s))
        return out

    def rates_target(self, now_s: float, command: tuple[float, float], state: np.ndarray
                     ) -> mavlink.MAVLink_set_attitude_target_message:
        """The SET_ATTITUDE_TARGET of the module doc."""
        return mavlink.MAVLink_set_attitude_target_message(
            time_boot_ms=int(round(now_s * 1000)) & 0xFFFFFFFF, target_system=self.sysid,
            target_component=AUTOPILOT_COMPID, type_mask=TYPE_MASK, q=[1.0, 0.0, 0.0, 0.0],
            body_roll_rate=self.roll_rate_for(command, state, self._held_gain_s),
            body_pitch_rate=0.0,
            body_yaw_rate=yaw_rate_ned_radps(float(state[4]), float(state[3])),
            thrust=thrust_of(command[0], self.params))
