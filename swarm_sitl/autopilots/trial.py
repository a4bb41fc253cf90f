"""One adapter against one personality on JSBSim, in-process: the height they fly.

:func:`fly_trial` runs the companion's side (an adapter fed by a
:class:`~follower_firmware.autopilot.estimate.TelemetryEstimate`) and the autopilot's (a
personality's loops on a :class:`~swarm_sitl.backends.jsbsim_fdm.JsbsimBackend`) as the
SITL does over the serial port, every message encoded and decoded, but without processes:
the adapter's 10 Hz exchange, the personality's loop at ``LOOP_HZ``, the FDM at 120 Hz.
The firmware's command comes from a bank schedule (:func:`bank_command`), so a flight can
hold a 35 deg turn the way a formation manoeuvre does.

The rules the adapters used to send are kept here as :class:`MaskSevenArduPlane` and
:class:`HeadingRatePx4`, to show what they do to the height.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np

from follower_firmware.autopilot import AdapterConfig, make_adapter
from follower_firmware.autopilot.arduplane import ArduPlaneAdapter
from follower_firmware.autopilot.base import AUTOPILOT_COMPID, COMPANION_COMPID, Adapter
from follower_firmware.autopilot.estimate import TelemetryEstimate
from follower_firmware.autopilot.px4 import Px4Adapter
from follower_firmware.link import MavCodec, mavlink
from follower_firmware.messages import thrust_of
from follower_firmware.params import FirmwareParams
from follower_firmware.surfaces import AirState, Surfaces
from follower_firmware.swarm import G_MPS2
from swarm_sitl.autopilots import make_personality
from swarm_sitl.autopilots.air import AirDemand, ServoLoops
from swarm_sitl.autopilots.base import LOOP_HZ
from swarm_sitl.backends import BackendError
from swarm_sitl.backends.jsbsim_fdm import JsbsimBackend
from swarm_sitl.model.config import Scenario, load_scenario

EXCHANGE_S = 0.1


def _servo_step(servo: ServoLoops, demand: AirDemand, air: AirState, dt_s: float) -> Surfaces:
    return servo.step(demand, air, dt_s)

Command = Callable[[float, np.ndarray], tuple[float, float]]


class MaskSevenArduPlane(ArduPlaneAdapter):
    """The ArduPlane rule before: type_mask 7 (body rates ignored), pitch 0 in the
    quaternion and the thrust of the commanded acceleration, which forces roll, pitch and
    throttle (see :mod:`follower_firmware.autopilot.arduplane`); the roll as today."""

    def attitude_target(self, now_s: float, command: tuple[float, float], state: np.ndarray
                        ) -> mavlink.MAVLink_set_attitude_target_message:
        """The old SET_ATTITUDE_TARGET."""
        msg = super().attitude_target(now_s, command, state)
        msg.type_mask = 7
        msg.thrust = thrust_of(command[0], self.params)
        return msg


class HeadingRatePx4(Px4Adapter):
    """The PX4 rule before: the heading rate ``g tan(phi) / v`` as the body yaw rate, 0 as
    the pitch rate, the thrust of the commanded acceleration, and the measured roll rate
    plus the commanded acceleration times a continuous-loop gain."""

    def rates_target(self, now_s: float, command: tuple[float, float], state: np.ndarray
                     ) -> mavlink.MAVLink_set_attitude_target_message:
        """The old SET_ATTITUDE_TARGET."""
        msg = super().rates_target(now_s, command, state)
        gain = self.cfg.period_s / -math.expm1(-self.cfg.period_s / self.cfg.rate_tc_s)
        rate = float(state[5]) + command[1] * gain
        msg.body_roll_rate = min(max(rate, -self.params.w_max_radps), self.params.w_max_radps)
        v, phi = float(state[4]), float(state[3])
        msg.body_pitch_rate = 0.0
        msg.body_yaw_rate = G_MPS2 / v * math.tan(phi) if v > 0 else 0.0
        msg.thrust = thrust_of(command[0], self.params)
        return msg


def make_trial_adapter(autopilot: str, rules: str, sysid: int, params: FirmwareParams,
                       cfg: AdapterConfig) -> Adapter:
    """The adapter for ``autopilot`` with the ``new`` rules or the ``old`` ones."""
    if rules == "new":
        return make_adapter(autopilot, sysid, params, cfg)
    if rules != "old":
        raise ValueError(f"rules must be 'new' or 'old', got {rules!r}")
    if autopilot == "arduplane":
        return MaskSevenArduPlane(sysid, params, cfg)
    return HeadingRatePx4(sysid, params, cfg)


def bank_command(schedule: Sequence[tuple[float, float]], params: FirmwareParams,
                 speed_mps: float = 15.0) -> Command:
    """The firmware's command that flies the bank of ``schedule`` ((from time s, bank deg)
    pairs, the last one before now holds) at ``speed_mps``: a damped roll-acceleration
    law within the firmware's limits, and a speed hold."""
    def command(t_s: float, state: np.ndarray) -> tuple[float, float]:
        bank = 0.0
        for start_s, bank_deg in schedule:
            if t_s >= start_s:
                bank = math.radians(bank_deg)
        alpha = 4.0 * (bank - float(state[3])) - 3.0 * float(state[5])
        a_v = 0.5 * (speed_mps - float(state[4]))
        lim_a, lim_v = params.alpha_phi_max_radps2, params.a_v_max_mps2
        return min(max(a_v, -lim_v), lim_v), min(max(alpha, -lim_a), lim_a)
    return command


@dataclass(frozen=True)
class Trace:
    """What one trial flew, sampled at each exchange."""

    t_s: np.ndarray
    height_m: np.ndarray
    """height above the start (m)"""
    bank_deg: np.ndarray
    speed_mps: np.ndarray
    roll_rate_degps: np.ndarray
    alpha_radps2: np.ndarray
    """the firmware's roll acceleration commanded at the start of each exchange"""
    diverged: str | None = None
    """why the FDM gave up before the end (its BackendError), or None"""

    @property
    def worst_loss_m(self) -> float:
        """The largest height lost below the start (m, >= 0); infinite if the FDM gave up."""
        if self.diverged is not None:
            return math.inf
        return float(max(0.0, -self.height_m.min()))

    @property
    def worst_error_m(self) -> float:
        """The largest height error either way (m); infinite if the FDM gave up."""
        if self.diverged is not None:
            return math.inf
        return float(np.abs(self.height_m).max())


def fly_trial(autopilot: str, rules: str, command: Command, duration_s: float,
              sc: Scenario | None = None, tc_scale: float = 1.0, sysid: int = 2) -> Trace:
    """Fly ``duration_s`` of ``command`` through the ``autopilot``'s adapter (``rules``
    new or old) and personality on JSBSim; the height and bank at each exchange."""
    sc = sc if sc is not None else load_scenario("keep")
    params = FirmwareParams()
    start = np.array([0.0, 0.0, math.pi / 2, 0.0, sc.formation.speed_mps, 0.0])
    backend = JsbsimBackend(sc, start, (0.0, 0.0))
    pers = make_personality(autopilot, sysid, sc, (0.0, 0.0), tc_scale=tc_scale)
    lim = sc.model.limits
    adapter = make_trial_adapter(autopilot, rules, sysid, params, AdapterConfig(
        v_min_mps=lim.v_min_mps, v_max_mps=lim.v_max_mps, thrust_trim=pers.servo.gains
        .throttle_trim, rate_loop_hz=LOOP_HZ))
    companion = MavCodec(sysid, COMPANION_COMPID)
    autopilot_codec = MavCodec(sysid, AUTOPILOT_COMPID)
    reader = MavCodec(0, 0)
    estimate = TelemetryEstimate(start)
    h0 = backend.air_state.alt_m
    per_exchange = round(EXCHANGE_S * LOOP_HZ)
    rows: list[tuple[float, float, float, float, float, float]] = []
    demand_dt = 1.0 / LOOP_HZ
    throttle = 0.0
    diverged: str | None = None
    for k in range(round(duration_s / EXCHANGE_S)):
        now = k * EXCHANGE_S
        cmd = command(now, estimate.state)
        for msg in adapter.step(now, cmd, estimate.state, estimate.air_data):
            for got in reader.parse(companion.encode(msg)):
                for ack in pers.receive(got, now, backend.truth):
                    for back in reader.parse(autopilot_codec.encode(ack)):
                        adapter.receive(back, now)
        try:
            for j in range(per_exchange):
                t = now + j * demand_dt
                demand = pers.control_air(t, backend.truth, backend.air_state, demand_dt)
                throttle = demand.throttle
                backend.advance_with(partial(_servo_step, pers.servo, demand), demand_dt)
        except BackendError as exc:
            diverged = str(exc)
            break
        end = now + EXCHANGE_S
        for msg in pers.telemetry(end, backend.truth, throttle, backend.air_data):
            for got in reader.parse(autopilot_codec.encode(msg)):
                adapter.receive(got, end)
                estimate.update(got)
        truth = backend.truth
        rows.append((end, backend.air_state.alt_m - h0, math.degrees(float(truth[3])),
                     float(truth[4]), math.degrees(float(truth[5])), cmd[1]))
    arr = np.array(rows)
    return Trace(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4], arr[:, 5], diverged)


def bank_prediction_error_deg(trace: Trace, params: FirmwareParams,
                              horizon_s: float = 0.5) -> float:
    """RMS (deg) of how far the bank flown ends from the kinematic model's prediction,
    ``horizon_s`` (the leader's decision step) after each exchange: the model started from
    the bank and roll rate flown then and driven by the firmware's commands, as the leader
    predicts a follower; infinite if the FDM gave up."""
    if trace.diverged is not None:
        return math.inf
    n = round(horizon_s / EXCHANGE_S)
    phi_all, w_all = np.radians(trace.bank_deg), np.radians(trace.roll_rate_degps)
    errors = []
    for k in range(len(phi_all) - n):
        phi, w = float(phi_all[k]), float(w_all[k])
        for j in range(1, n + 1):  # the command of the exchange that ends at row k + j
            w_new = min(max(w + float(trace.alpha_radps2[k + j]) * EXCHANGE_S,
                            -params.w_max_radps), params.w_max_radps)
            phi = min(max(phi + 0.5 * (w + w_new) * EXCHANGE_S, -params.phi_max_rad),
                      params.phi_max_rad)
            w = w_new
        errors.append(phi - float(phi_all[k + n]))
    return math.degrees(math.sqrt(float(np.mean(np.square(errors)))))
