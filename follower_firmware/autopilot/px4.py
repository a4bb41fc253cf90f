"""The ``px4`` adapter: offboard body rates + thrust, streamed before the switch.

What PX4 does with it (``docs/en/flight_modes/offboard.md``;
``src/modules/commander/Commander.cpp``, the offboard checks and ``COM_OF_LOSS_T`` /
``COM_OBL_RC_ACT``; ``src/modules/fw_rate_control/FixedwingRateControl.cpp``, which in
offboard with ``ATTITUDE_IGNORE`` takes ``vehicle_rates_setpoint`` (roll, pitch and yaw body
rates) straight from the MAVLink receiver and bypasses ``FixedwingAttitudeControl``): a
fixed-wing in offboard flies ``SET_ATTITUDE_TARGET`` as attitude + thrust or, with
``ATTITUDE_IGNORE`` set, body rates + thrust. Offboard is entered only while a setpoint
stream of at least 2 Hz has been arriving for more than a second; when the stream stops for
``COM_OF_LOSS_T`` (1 s) the commander leaves offboard for ``COM_OBL_RC_ACT``.

Because the attitude controller is bypassed, nothing in PX4 adds the pitch and yaw rates a
turn needs: the setpoint must carry them. ``FixedwingAttitudeControl``'s own yaw and pitch
controllers (``fw_att_control/ecl_yaw_controller.cpp``, ``ecl_pitch_controller.cpp``) turn the
coordinated turn's Euler yaw rate ``psi_dot = g tan(phi) / v`` into body rates by the
kinematic relation ``q = sin(phi) cos(theta) psi_dot``, ``r = cos(phi) cos(theta) psi_dot``;
level (theta = 0) that is ``q = g sin(phi) tan(phi) / v`` and ``r = g sin(phi) / v``. Sending
``psi_dot`` itself as the body yaw rate, and 0 as the pitch rate, over-yaws by ``1/cos(phi)``
(22 % at 35 deg) and leaves the nose to drop.

For the same reason nothing in PX4 holds height or airspeed in this mode (TECS runs only
in PX4's own position modes): the companion closes both. The height loop turns the height
error into a pitch target and that into an Euler pitch rate, which joins the turn's rates:

    theta_cmd = clip(kh (h_ref - h) - kd climb + I_h, ±PITCH_MAX)   I_h += ki (h_ref - h) T
    theta_dot = (theta_cmd - theta) / PITCH_TC_S

with ``h_ref`` the first height the autopilot reported and ``I_h`` starting at its pitch
then (the trim). The speed loop tracks the airspeed reference ``v_ref`` (the commanded
acceleration integrated, ``follower_firmware.autopilot.base``):

    thrust = clip(thrust_trim + a_v / (2 a_v_max) + kv (v_ref - v) + I_v, 0, 1)
    I_v += kvi (v_ref - v) T

Without a height report (``air`` None) the pitch terms are 0. So this adapter streams from
its first step, every ``period_s`` (0.1 s: 10 Hz), in any mode:

    type_mask       = ATTITUDE_IGNORE  (= 128: rates and thrust used)
    body_roll_rate  = clip(w + (w_end + (phi_ref - phi) / roll_tc_s - w) G / T, ±w_max)
    body_pitch_rate = cos(phi) theta_dot + sin(phi) cos(theta) g tan(phi) / v
    body_yaw_rate   = -sin(phi) theta_dot + cos(phi) cos(theta) g tan(phi) / v
    thrust          = the speed loop's
    q               = (1, 0, 0, 0)  (ignored)

level and at the height (theta_dot = 0) the rates are ``q = g sin(phi) tan(phi) / v`` and
``r = g sin(phi) / v``.

with ``w_end`` the roll reference's rate (``follower_firmware.autopilot.base``) at the end
of the hold and ``phi_ref - phi`` its bank error now, closed over ``roll_tc_s``: on the
reference that is ``w + alpha_phi G``. ``G`` is the held-period gain: the autopilot's rate
loop (a first-order loop of ``rate_tc_s`` sampled at ``rate_loop_hz``) closes ``c = 1 - (1 -
1 / (rate_loop_hz rate_tc_s))^n`` of the rate error in the ``n`` loop steps one setpoint is
held, so ``G = T / c`` makes the roll rate change by ``alpha_phi T`` over the hold ``T``.
``T`` is the interval at which the setpoints really go out (the last one measured, at least
``period_s``), not the nominal period.
That loop is not taken on trust either: ``rate_tc_s`` is the prior of the roll response the
adapter identifies from the reports (``follower_firmware.autopilot.identify``: over each
nominal hold the roll rate answers the body roll rate sent, ``w' = a w + b p``). Per loop
step that is a first-order loop closing ``r = 1 - a^(1/n)`` of the error toward ``K p``
(``K = b / (1 - a)``, 1 when the rate controller's feed-forward matches the airframe), so
for a hold of ``m`` steps, ``c = 1 - (1 - r)^m``, the rate that lands on ``wanted`` is
``(wanted - (1 - c) w) / (K c)``; with the prior (``r = 1 / (rate_loop_hz rate_tc_s)``,
``K = 1``) that is the formula above.

**Anti-windup of the roll reference.** The body roll rate sent is kept within the swarm's
``w_max``, as PX4 keeps its own within ``FW_R_RMAX`` (set at least as high: the roll
controller's limit, ``FixedwingAttitudeControl::parameters_update``). A rate controller
slower than assumed (``FW_RR_FF``, ``FW_RR_P``, ``FW_RR_I`` lower than tuned) reaches that
rate late in a quick reversal, and the bank falls behind the reference for as long as the
rate sent sits at the limit; chasing that lag when the reversal eases off kept the rate at
the limit and carried the bank past the one the leader planned. So where the rate that
lands on ``wanted`` is beyond the limit, the reference's bank is moved back to what the
saturated hold can reach, ``phi + (w_reach - w_end) roll_tc_s`` with
``w_reach = K c w_max + (1 - c) w``, and never away from the bank flown (back-calculation,
as a PI controller's integrator is unwound at saturation). The leader plans every step
from the bank reported, so nothing it needs is given up.

It asks for offboard (``MAV_CMD_DO_SET_MODE``, main mode 6) once it has streamed for
``stream_before_switch_s`` (1.2 s), again each ``mode_retry_s`` while the autopilot reports
another mode (after a loss action PX4 does not return to offboard by itself).
"""

from __future__ import annotations

import math

import numpy as np

from follower_firmware.autopilot.base import AUTOPILOT_COMPID, Adapter, AdapterConfig, Due
from follower_firmware.autopilot.identify import RollResponse
from follower_firmware.link import mavlink
from follower_firmware.messages import thrust_of
from follower_firmware.params import FirmwareParams
from follower_firmware.swarm import G_MPS2

MAIN_OFFBOARD = 6
"""``PX4_CUSTOM_MAIN_MODE_OFFBOARD``"""
OFFBOARD_CODE = MAIN_OFFBOARD << 16
"""HEARTBEAT.custom_mode of offboard (main mode in bits 16-23, sub mode in 24-31)"""
TYPE_MASK = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
MAX_HOLD_S = 0.5
"""longest hold the gain is computed for: PX4 drops offboard under 2 Hz anyway"""
HEIGHT_KP_RAD_PER_M = 0.05
HEIGHT_KD_RAD_PER_MPS = 0.05
HEIGHT_KI_RAD_PER_M_S = 0.005
PITCH_MAX_RAD = 0.3
PITCH_TC_S = 0.5
"""the companion's height loop (module doc): gentler than the airframe's own pitch loop"""
SPEED_KP_PER_MPS = 0.1
SPEED_KI_PER_M = 0.05


def coordinated_turn_rates(speed_mps: float, roll_rad: float, pitch_rad: float = 0.0,
                           theta_dot_radps: float = 0.0, g_mps2: float = G_MPS2
                           ) -> tuple[float, float]:
    """Body (pitch, yaw) rates in rad/s of a coordinated turn at bank ``roll_rad`` with the
    Euler pitch rate ``theta_dot_radps``: the Euler rates (theta_dot, g tan(phi) / v)
    resolved into the body axes (module doc)."""
    psi_dot = g_mps2 * math.tan(roll_rad) / speed_mps if speed_mps > 0 else 0.0
    c = math.cos(pitch_rad) * psi_dot
    sin_phi, cos_phi = math.sin(roll_rad), math.cos(roll_rad)
    return (cos_phi * theta_dot_radps + sin_phi * c,
            -sin_phi * theta_dot_radps + cos_phi * c)


def held_gain_s(hold_s: float, rate_tc_s: float, loop_hz: float) -> float:
    """Rate error per roll acceleration (s) that changes the rate by ``alpha * hold_s``
    while a discrete first-order loop at ``loop_hz`` tracks it for ``hold_s`` (module doc)."""
    steps = max(1, round(hold_s * loop_hz))
    per_step = min(1.0, 1.0 / (loop_hz * rate_tc_s))
    closed = 1.0 - (1.0 - per_step) ** steps
    return hold_s / closed


class Px4Adapter(Adapter):
    """Companion side of PX4 fixed-wing offboard rate control."""

    name = "px4"
    wanted_mode = (MAIN_OFFBOARD, 0)

    def __init__(self, sysid: int, params: FirmwareParams, cfg: AdapterConfig) -> None:
        super().__init__(sysid, params, cfg)
        self._stream = Due()
        self._stream_since_s: float | None = None
        self._last_sent_s: float | None = None
        self.hold_s = cfg.period_s
        """the interval the setpoints last went out at (the hold the gain is made for)"""
        self.h_ref_m: float | None = None
        """the height the companion holds (module doc); None until one was reported"""
        self._i_height = 0.0
        self._i_speed = 0.0
        self._steps = max(1, round(cfg.period_s * cfg.rate_loop_hz))
        closed = cfg.period_s / held_gain_s(cfg.period_s, cfg.rate_tc_s, cfg.rate_loop_hz)
        self.response = RollResponse(1.0 - closed, closed)
        """the rate loop's response identified online (module doc)"""
        self._sent: tuple[float, float] | None = None
        """(w, body roll rate) of the last setpoint: the hold to learn from"""

    def mode_code(self) -> int:
        """Offboard's custom_mode."""
        return OFFBOARD_CODE

    def _step(self, now_s: float, command: tuple[float, float], state: np.ndarray
              ) -> list[mavlink.MAVLink_message]:
        out: list[mavlink.MAVLink_message] = []
        if self._stream(now_s, self.cfg.period_s):
            if self._stream_since_s is None:
                self._stream_since_s = now_s
            if self._last_sent_s is not None:
                held_s = now_s - self._last_sent_s
                self.hold_s = min(max(held_s, self.cfg.period_s), MAX_HOLD_S)
                if self._sent is not None and \
                        abs(held_s - self.cfg.period_s) <= 0.1 * self.cfg.period_s:
                    w0, rate = self._sent
                    # only a rate error teaches the one-hold response: a held rate
                    # (u = w) shows the integrator's steady state instead
                    self.response.update(w0, rate, float(state[5]), excitation=rate - w0)
            self._last_sent_s = now_s
            out.append(self.rates_target(now_s, command, state))
        streamed_s = 0.0 if self._stream_since_s is None else now_s - self._stream_since_s
        if not self.in_wanted_mode() and streamed_s >= self.cfg.stream_before_switch_s:
            out.extend(self._mode_request_msg(now_s))
        return out

    def rates_target(self, now_s: float, command: tuple[float, float], state: np.ndarray
                     ) -> mavlink.MAVLink_set_attitude_target_message:
        """The SET_ATTITUDE_TARGET of the module doc."""
        pitch, theta_dot = self.height_loop()
        q_radps, r_radps = coordinated_turn_rates(float(state[4]), float(state[3]), pitch,
                                                  theta_dot)
        roll_rate = self.roll_rate(command, state)
        self._sent = (float(state[5]), roll_rate)
        return mavlink.MAVLink_set_attitude_target_message(
            time_boot_ms=int(round(now_s * 1000)) & 0xFFFFFFFF, target_system=self.sysid,
            target_component=AUTOPILOT_COMPID, type_mask=TYPE_MASK, q=[1.0, 0.0, 0.0, 0.0],
            body_roll_rate=roll_rate,
            body_pitch_rate=q_radps, body_yaw_rate=r_radps,
            thrust=self.speed_loop(command, state))

    def closed_fraction(self) -> float:
        """``c``: the part of the rate error the identified loop closes in one hold of
        ``hold_s`` (module doc)."""
        per_step = 1.0 - self.response.a ** (1.0 / self._steps)
        steps = max(1, round(self.hold_s * self.cfg.rate_loop_hz))
        return float(1.0 - (1.0 - per_step) ** steps)

    def roll_rate(self, command: tuple[float, float], state: np.ndarray) -> float:
        """The body roll rate of the module doc, within ±w_max; where that limit cuts it,
        the roll reference's bank is given back (the module doc's anti-windup)."""
        phi, w = float(state[3]), float(state[5])
        phi_ref = self.ref[0] if self.ref is not None else phi
        w_end = self.reference_ahead(command, self.hold_s)[1]
        wanted = w_end + (phi_ref - phi) / self.cfg.roll_tc_s
        closed = self.closed_fraction()
        per_rate = self.response.gain * closed
        rate = (wanted - (1.0 - closed) * w) / per_rate
        lim = self.params.w_max_radps
        sent = min(max(rate, -lim), lim)
        if sent != rate and self.ref is not None:
            # the most this hold can reach, and the bank lag that leaves: the reference
            # keeps no more than that, and only ever moves toward the bank flown
            reach = sent * per_rate + (1.0 - closed) * w
            kept = phi + (reach - w_end) * self.cfg.roll_tc_s
            if (phi_ref - phi) * (kept - phi_ref) <= 0:
                self.ref = (kept, self.ref[1])
        return sent

    def height_loop(self) -> tuple[float, float]:
        """(pitch, Euler pitch rate) in rad, rad/s of the module doc's height loop, for one
        hold; (0, 0) while no height was reported."""
        air = self.air
        if air is None:
            return 0.0, 0.0
        if self.h_ref_m is None:
            self.h_ref_m, self._i_height = air.alt_msl_m, air.pitch_rad
        err = self.h_ref_m - air.alt_msl_m
        raw = HEIGHT_KP_RAD_PER_M * err - HEIGHT_KD_RAD_PER_MPS * air.climb_mps + self._i_height
        cmd = min(max(raw, -PITCH_MAX_RAD), PITCH_MAX_RAD)
        if cmd == raw:  # no wind-up while saturated
            self._i_height += HEIGHT_KI_RAD_PER_M_S * err * self.hold_s
        return air.pitch_rad, (cmd - air.pitch_rad) / PITCH_TC_S

    def speed_loop(self, command: tuple[float, float], state: np.ndarray) -> float:
        """The thrust of the module doc's speed loop, for one hold."""
        v = float(state[4])
        err = (v if self.v_ref is None else self.v_ref) - v
        raw = self.cfg.thrust_trim + thrust_of(command[0], self.params) - 0.5 \
            + SPEED_KP_PER_MPS * err + self._i_speed
        out = min(max(raw, 0.0), 1.0)
        if out == raw or err * (raw - out) < 0:
            self._i_speed += SPEED_KI_PER_M * err * self.hold_s
        return out
