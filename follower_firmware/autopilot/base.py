"""What every autopilot adapter shares: its settings, the mode handshake, the heartbeat, and
the roll reference.

An adapter learns the autopilot's mode from its ``HEARTBEAT`` (``custom_mode``) and from the
``COMMAND_ACK`` of its own mode request, asks for the mode it needs with
``MAV_CMD_DO_SET_MODE`` (``param1 = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``, ``param2``/``param3``
the autopilot's own mode numbers) at most once per ``mode_retry_s``, and sends its own
``HEARTBEAT`` (``MAV_TYPE_ONBOARD_CONTROLLER``) once a second, as a companion computer does.

The roll reference: the firmware's command is a roll *acceleration*, which the kinematic
model (and the leader's prediction) integrate into a roll rate and a bank that then hold.
An airframe does not hold its bank by itself (a flying wing rolls back toward level or
away from it), and an autopilot asked only for "the rate it has now plus a little" lets it.
So each adapter integrates the kinematic model's bank and roll rate ``(phi_ref, w_ref)``
under the commands it was given (the one in force since its last step, within the bank
and rate limits), starting from the reported state, pulled toward it (the rate over
``RATE_ANCHOR_S``, 0.5 s, so the firmware, which steers on the reported rate, and the
reference never integrate against each other; the bank over ``BANK_ANCHOR_S``, 3 s, long
enough to hold a bank the airframe leaves) and kept within ``BANK_LEASH_RAD`` and
``RATE_LEASH_RADPS`` of it, and asks the autopilot to fly that reference. The airspeed
likewise: ``v_ref`` integrates the commanded acceleration within the airspeed envelope and
``SPEED_LEASH_MPS`` of the airspeed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follower_firmware.kinematics import FlightLimits
from follower_firmware.link import mavlink
from follower_firmware.params import FirmwareParams
from follower_firmware.telemetry import AirData

COMPANION_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
"""191: the component id a companion computer uses inside its autopilot's system"""
AUTOPILOT_COMPID = mavlink.MAV_COMP_ID_AUTOPILOT1
_SLACK_S = 1e-6
BANK_LEASH_RAD = 0.15
RATE_LEASH_RADPS = 0.3
SPEED_LEASH_MPS = 2.0
BANK_ANCHOR_S = 3.0
RATE_ANCHOR_S = 0.5


@dataclass(frozen=True)
class AdapterConfig:
    """How an adapter drives its autopilot; times are simulation seconds."""

    period_s: float = 0.1
    """setpoint stream period (10 Hz): inside ArduPlane's 3 s hold, PX4's >= 2 Hz and 10 Hz"""
    roll_tc_s: float = 0.5
    """the autopilot's roll-angle time constant (ArduPlane RLL2SRV_TCONST): rate = error / tc"""
    rate_tc_s: float = 0.1
    """the autopilot's roll-rate loop time constant: roll acceleration = rate error / tc"""
    thrust_trim: float = 0.5
    """PX4: the throttle of level flight at cruise (its FW_THR_TRIM, set per airframe): 0.5
    on the planar airframe, whose throttle model is centred there; the adapter's speed loop
    integrates what this misses"""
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
    speed_step_mps: float = 0.2
    """ArduPlane: ... and whenever it moved by this much"""
    speed_tc_s: float = 2.5
    """ArduPlane: the time constant its TECS closes an airspeed error in: half of
    TECS_TIME_CONST (5 s), as the throttle (total energy) and the pitch (energy balance)
    each close the kinetic-energy error over it; the target leads the airspeed reference
    by the commanded acceleration times this"""
    v_min_mps: float = FlightLimits.v_min_mps
    v_max_mps: float = FlightLimits.v_max_mps
    """the autopilot's airspeed envelope (ArduPlane ARSPD_FBW_MIN / ARSPD_FBW_MAX): its own
    setting, the swarm's flight limits' speeds when a scenario drives it"""

    def __post_init__(self) -> None:
        for name in ("period_s", "roll_tc_s", "rate_tc_s", "rate_loop_hz", "mode_retry_s",
                     "speed_resend_s", "speed_step_mps", "speed_tc_s", "v_min_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"adapter {name} must be a positive number, got {value}")
        if not 0.0 <= self.thrust_trim <= 1.0:
            raise ValueError(f"adapter thrust_trim must be in [0, 1], got {self.thrust_trim}")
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
        self.air: AirData | None = None
        """what the autopilot last reported beyond the planar state (the step's ``air``)"""
        self.ref: tuple[float, float] | None = None
        """(phi_ref_rad, w_ref_radps): the roll reference (module doc), None before a step"""
        self.v_ref: float | None = None
        """the airspeed reference (m/s, module doc), None before a step"""
        self._ref_s = 0.0
        self._ref_alpha = 0.0
        self._ref_a_v = 0.0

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

    def step(self, now_s: float, command: tuple[float, float], state: np.ndarray,
             air: AirData | None = None) -> list[mavlink.MAVLink_message]:
        """Messages for the autopilot at ``now_s``: the firmware's ``command`` (a_v_mps2,
        alpha_phi_radps2) for a vehicle in ``state`` (6,), as the companion estimates it;
        ``air`` the height, pitch and climb the autopilot reports (None: not known)."""
        self.air = air
        self._advance_reference(now_s, command, state)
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

    def _advance_reference(self, now_s: float, command: tuple[float, float],
                           state: np.ndarray) -> None:
        """Integrate the roll reference to ``now_s`` (module doc)."""
        lim = self.params
        phi, w, v = float(state[3]), float(state[5]), float(state[4])
        if self.ref is None or self.v_ref is None:
            phi_ref, w_ref, v_ref = phi, w, v
        else:
            dt = max(0.0, now_s - self._ref_s)
            v_ref = self.v_ref + self._ref_a_v * dt
            phi_ref, w_ref = self.ref
            w_new = min(max(w_ref + self._ref_alpha * dt, -lim.w_max_radps), lim.w_max_radps)
            phi_ref += 0.5 * (w_ref + w_new) * dt
            w_ref = w_new
            if abs(phi_ref) >= lim.phi_max_rad:  # the model stops its roll at the limit
                phi_ref = math.copysign(lim.phi_max_rad, phi_ref)
                w_ref = 0.0 if w_ref * phi_ref > 0 else w_ref
            # pulled toward the reported state, so it never runs far on its own
            phi_ref += (phi - phi_ref) * min(1.0, dt / BANK_ANCHOR_S)
            w_ref += (w - w_ref) * min(1.0, dt / RATE_ANCHOR_S)
            phi_ref = min(max(phi_ref, phi - BANK_LEASH_RAD), phi + BANK_LEASH_RAD)
            w_ref = min(max(w_ref, w - RATE_LEASH_RADPS), w + RATE_LEASH_RADPS)
        self.ref = (phi_ref, w_ref)
        self.v_ref = min(max(v_ref, v - SPEED_LEASH_MPS, self.cfg.v_min_mps),
                         v + SPEED_LEASH_MPS, self.cfg.v_max_mps)
        self._ref_s, self._ref_a_v, self._ref_alpha = now_s, command[0], command[1]

    def reference_ahead(self, command: tuple[float, float], ahead_s: float
                        ) -> tuple[float, float]:
        """(bank, roll rate) of the reference ``ahead_s`` from now under ``command``."""
        phi_ref, w_ref = self.ref if self.ref is not None else (0.0, 0.0)
        alpha = command[1]
        w_new = min(max(w_ref + alpha * ahead_s, -self.params.w_max_radps),
                    self.params.w_max_radps)
        return phi_ref + 0.5 * (w_ref + w_new) * ahead_s, w_new
