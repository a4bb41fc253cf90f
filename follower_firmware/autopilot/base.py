"""What every autopilot adapter shares: its settings, the mode handshake, the heartbeat.

An adapter learns the autopilot's mode from its ``HEARTBEAT`` (``custom_mode``) and from the
``COMMAND_ACK`` of its own mode request, asks for the mode it needs with
``MAV_CMD_DO_SET_MODE`` (``param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``, ``param2``/``param3``
the autopilot's own mode numbers) at most once per ``mode_retry_s``, and sends its own
``HEARTBEAT`` (``MAV_TYPE_ONBOARD_CONTROLLER``) once a second, as a companion computer does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follower_firmware.kinematics import FlightLimits
from follower_firmware.link import mavlink
from follower_firmware.params import FirmwareParams

COMPANION_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
"""191: the component id a companion computer uses inside its autopilot's system"""
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1
_SLACK_S = 1e-6


@dataclass(frozen=True)
class AdapterConfig:
    """How an adapter drives its autopilot; times are simulation seconds."""

    period_s: float = 0.1
    """setpoint stream period (10 Hz): inside ArduPlane's 3 s hold, PX4's >= 2 Hz and 10 Hz"""
    roll_tc_s: float = 0.5
    """the autopilot's roll-angle time constant (ArduPlane RLL2SRV_TCONST): rate = error / tc"""
    rate_tc_s: float = 0.1
    """the autopilot's roll-rate loop time constant: roll acceleration = rate error / tc"""
    rate_loop_hz: float = 40.0
    """the rate at which the autopilot's rate loop samples a held setpoint (a discrete loop
    closes ``1 - (1 - 1 / (rate_loop_hz tc))^n`` of the error in n steps, not the continuous
    ``1 - exp(-t / tc)``): 40 Hz is the SITL personality's loop; on an aircraft, the rate
    controller's rate (PX4 runs it on every gyro sample, where the two agree within 1 %)"""
    mode_retry_s: float = 1.0
    """a mode request not confirmed is repeated after this long"""
    stream_before_switch_s: float = 1.2
    """PX4: seconds of setpoint stream before asking for offboard (PX4 wants more than 1 s)"""
    speed_resend_s: float = 2.0
    """ArduPlane: the target airspeed is re-sent at least this often"""
    speed_step_mps: float = 0.5
    """ArduPlane: ... and whenever it moved by this much"""
    v_min_mps: float = FlightLimits.v_min_mps
    v_max_mps: float = FlightLimits.v_max_mps
    """the autopilot's airspeed envelope (ArduPlane ARSPD_FBW_MIN / ARSPD_FBW_MAX): its own
    setting, the swarm's flight limits' speeds when a scenario drives it"""

    def __post_init__(self) -> None:
        for name in ("period_s", "roll_tc_s", "rate_tc_s", "rate_loop_hz", "mode_retry_s",
                     "speed_resend_s", "speed_step_mps", "v_min_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"adapter {name} must be a positive number, got {value}")
        if not self.period_s < 0.5:
            raise ValueError(f"adapter period_s must be below 0.5 s (PX4 drops offboard under "
                             f"2 Hz), got {self.period_s}")
        if not self.stream_before_switch_s > 1.0:
            raise ValueError("adapter stream_before_switch_s must exceed 1 s (PX4 enables "
                             f"offboard only after a second of stream), got "
                             f"{self.stream_before_switch_s}")
        if not self.v_max_mps > self.v_min_mps:
            raise ValueError(f"adapter v_max_mps ({self.v_max_mps}) must exceed v_min_mps "
                             f"({self.v_min_mps})")


class Due:
    """A periodic event on simulation time: due at the first call, then every period."""

    def __init__(self) -> None:
        self.last_s = -math.inf

    def __call__(self, now_s: float, period_s: float) -> bool:
        """Whether it is due now (and if so, counts it as done)."""
        if now_s - self.last_s >= period_s - _SLACK_S:
            self.last_s = now_s
            return True
        return False


class Adapter:
    """Base of the adapters: mode tracking and the companion heartbeat (no I/O)."""

    name = "adapter"
    wanted_mode: tuple[int, int] | None = None
    """(main, sub) mode numbers to request with MAV_CMD_DO_SET_MODE; None: no switch"""

    def __init__(self, sysid: int, params: FirmwareParams, cfg: AdapterConfig) -> None:
        self.sysid = sysid
        self.params = params
        self.cfg = cfg
        self.autopilot_mode: int | None = None
        """the autopilot's custom_mode as last reported"""
        self._heartbeat = Due()
        self._mode_request = Due()

    @property
    def drives_directly(self) -> bool:
        """True when the host applies the command to the vehicle itself (native)."""
        return False

    def mode_code(self) -> int | None:
        """The custom_mode value the wanted mode shows in the autopilot's HEARTBEAT."""
        return None

    def in_wanted_mode(self) -> bool:
        """Whether the autopilot reports the mode this adapter needs."""
        code = self.mode_code()
        return code is None or self.autopilot_mode == code

    def receive(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        """Take one message from the autopilot (its own component only)."""
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (self.sysid, AUTOPILOT_COMPID):
            return
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.autopilot_mode = int(msg.custom_mode)
        elif kind == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_DO_SET_MODE \
                and msg.result == mavlink.MAV_RESULT_ACCEPTED:
            self.autopilot_mode = self.mode_code()

    def step(self, now_s: float, command: tuple[float, float], state: np.ndarray
             ) -> list[mavlink.MAVLink_message]:
        """Messages for the autopilot at ``now_s``: the firmware's ``command`` (a_v_mps2,
        alpha_phi_radps2) for a vehicle in ``state`` (6,), as the companion estimates it."""
        out: list[mavlink.MAVLink_message] = []
        if self._heartbeat(now_s, 1.0):
            out.append(mavlink.MAVLink_heartbeat_message(
                type=mavlink.MAV_TYPE_ONBOARD_CONTROLLER, autopilot=mavlink.MAV_AUTOPILOT_INVALID,
                base_mode=0, custom_mode=0, system_status=mavlink.MAV_STATE_ACTIVE,
                mavlink_version=3))
        out.extend(self._step(now_s, command, state))
        return out

    def _step(self, now_s: float, command: tuple[float, float], state: np.ndarray
              ) -> list[mavlink.MAVLink_message]:
        return []

    def _mode_request_msg(self, now_s: float) -> list[mavlink.MAVLink_message]:
        """A DO_SET_MODE for the wanted mode, unless one went out within mode_retry_s."""
        if self.wanted_mode is None or not self._mode_request(now_s, self.cfg.mode_retry_s):
            return []
        main, sub = self.wanted_mode
        return [mavlink.MAVLink_command_long_message(
            target_system=self.sysid, target_component=AUTOPILOT_COMPID,
            command=mavlink.MAV_CMD_DO_SET_MODE, confirmation=0,
            param1=float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), param2=float(main),
            param3=float(sub), param4=0.0, param5=0.0, param6=0.0, param7=0.0)]

    def roll_rate_for(self, command: tuple[float, float], state: np.ndarray,
                      gain_s: float | None = None) -> float:
        """The roll rate whose tracking by the autopilot's rate loop (time constant
        ``rate_tc_s``, or the rate error per roll acceleration ``gain_s``) gives the
        commanded roll acceleration, within ±w_max."""
        w = float(state[5])
        rate = w + command[1] * (self.cfg.rate_tc_s if gain_s is None else gain_s)
        return min(max(rate, -self.params.w_max_radps), self.params.w_max_radps)
