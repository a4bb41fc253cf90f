"""What both personalities share: the airframe's limits, the loops, telemetry, commands.

The simulated airframe takes ``(a_v_mps2, alpha_phi_radps2)`` (the backend's command). Its
throttle model: ``a_v = (throttle - 0.5) * 2 a_v_max`` for throttle in [0, 1], so 50 %
holds the speed (the trim throttle). The loops every autopilot here runs, at ``LOOP_HZ``:

* roll angle -> roll rate: ``rate = clip((roll_cmd - phi) / roll_tc_s, ±w_max)``
* roll rate -> roll acceleration: ``alpha = clip((rate - w) / rate_tc_s, ±alpha_max)``
* airspeed hold (its own speed control, e.g. TECS): ``a_v = clip((v_cmd - v) / speed_tc_s,
  ±a_v_max)``
* loiter: a clockwise circle of ``radius_m`` round a centre, the course turned toward the
  circle by ``atan(2 (d - R) / R)``, the bank of the circle's turn rate plus the course error.

Telemetry each exchange: ``ATTITUDE``, ``LOCAL_POSITION_NED``, ``VFR_HUD``,
``GLOBAL_POSITION_INT`` (height, climb,
pitch, ground velocity and throttle as the airframe computes them where it has them, level
at ``alt_rel_m`` above home on the planar model); ``HEARTBEAT`` once a second and on every
mode change.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from follower_firmware.kinematics import FlightLimits
from follower_firmware.link import mavlink
from follower_firmware.params import Home
from follower_firmware.surfaces import AirState
from follower_firmware.swarm import G_MPS2, wrap_angle, yaw_rate_ned_radps
from follower_firmware.telemetry import AirData
from swarm_sitl.autopilots.air import AirDemand, ServoLoops
from swarm_sitl.model.config import Scenario

LOOP_HZ = 40.0
"""the personality's control loop rate (divides JSBSim's 120 Hz and a 0.1 s exchange)"""
_SLACK_S = 1e-6


@dataclass(frozen=True)
class AirframeLimits:
    """The simulated airframe's flight limits (the scenario's model), its cruise speed and
    its flight altitude."""

    flight: FlightLimits
    v_cruise_mps: float
    alt_rel_m: float = 100.0

    @classmethod
    def from_scenario(cls, sc: Scenario) -> AirframeLimits:
        """The limits a scenario's model and formation speed give."""
        return cls(flight=sc.model.limits, v_cruise_mps=sc.formation.speed_mps)


def _clip(value: float, limit: float) -> float:
    return min(max(value, -limit), limit)


def euler_roll_pitch(q: list[float]) -> tuple[float, float]:
    """(roll, pitch) in rad of a (w, x, y, z) quaternion, ZYX Euler angles."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(min(max(2 * (w * y - z * x), -1.0), 1.0))
    return roll, pitch


class Personality:
    """Base of the autopilot personalities (no I/O; simulation seconds)."""

    name = "autopilot"
    autopilot_type = mavlink.MAV_AUTOPILOT_GENERIC
    roll_tc_s = 0.5
    rate_tc_s = 0.1
    speed_tc_s = 2.0

    def __init__(self, sysid: int, limits: AirframeLimits, mode: int,
                 tc_scale: float = 1.0) -> None:
        if not (math.isfinite(tc_scale) and tc_scale > 0):
            raise ValueError(f"personality tc_scale must be a positive number, got {tc_scale}")
        self.tc_scale = tc_scale
        """how much slower than its defaults this autopilot's attitude loops are (a
        mismatch with what the adapter assumes)"""
        self.roll_tc_s = type(self).roll_tc_s * tc_scale
        self.rate_tc_s = type(self).rate_tc_s * tc_scale
        self.servo = ServoLoops()
        """the airframe's servo loops the demands of :meth:`control_air` are flown by"""
        self.origin_offset_m = (0.0, 0.0)
        """where this autopilot's EKF origin is from the swarm's home (x east, y north, m):
        LOCAL_POSITION_NED is reported from it, GLOBAL_POSITION_INT is not moved by it"""
        self.sysid = sysid
        self.limits = limits
        self.mode = mode
        """HEARTBEAT.custom_mode"""
        self.mode_changes: list[tuple[float, int]] = []
        """(time_s, new custom_mode) of every change, for tests and the log"""
        self.ignored = 0
        """messages the autopilot took no action on (wrong mode, unknown)"""
        self._heartbeat_s = -math.inf
        self._mode_changed = False

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode: int, now_s: float, state: np.ndarray) -> None:
        """Enter ``mode`` (custom_mode) at ``now_s``."""
        if mode != self.mode:
            self.mode = mode
            self.mode_changes.append((now_s, mode))
            self._mode_changed = True
            self.entered(mode, now_s, state)

    def entered(self, mode: int, now_s: float, state: np.ndarray) -> None:
        """Hook: a mode was just entered."""

    # ------------------------------------------------------------------ inputs
    def receive(self, msg: mavlink.MAVLink_message, now_s: float, state: np.ndarray
                ) -> list[mavlink.MAVLink_message]:
        """Act on one message from the companion; returns the answers (acks).

        SET_ATTITUDE_TARGET goes to :meth:`setpoint`, COMMAND_LONG / COMMAND_INT to
        :meth:`command` (acked with its result); anything else but a heartbeat is ignored,
        and so is a setpoint with a non-finite field (a command with one is denied).
        """
        kind = msg.get_type()
        if kind == "SET_ATTITUDE_TARGET":
            if all(math.isfinite(v) for v in (*msg.q, msg.body_roll_rate, msg.body_pitch_rate,
                                              msg.body_yaw_rate, msg.thrust)):
                self.setpoint(msg, now_s)
            else:
                self.ignored += 1
            return []
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if not all(math.isfinite(p) for p in (msg.param1, msg.param2, msg.param3)):
                return [self.ack(msg, int(mavlink.MAV_RESULT_DENIED))]
            return [self.ack(msg, self.command(msg, now_s, state))]
        self.ignored += kind != "HEARTBEAT"
        return []

    def setpoint(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        """Hook: a SET_ATTITUDE_TARGET arrived."""
        self.ignored += 1

    def command(self, msg: mavlink.MAVLink_message, now_s: float, state: np.ndarray) -> int:
        """Hook: a command arrived; returns its MAV_RESULT."""
        return int(mavlink.MAV_RESULT_UNSUPPORTED)

    @staticmethod
    def ack(msg: mavlink.MAVLink_message, result: int) -> mavlink.MAVLink_command_ack_message:
        """The COMMAND_ACK of a COMMAND_LONG / COMMAND_INT."""
        return mavlink.MAVLink_command_ack_message(
            command=msg.command, result=result, progress=0, result_param2=0,
            target_system=msg.get_srcSystem(), target_component=msg.get_srcComponent())

    # ------------------------------------------------------------------ loops
    def control(self, now_s: float, state: np.ndarray) -> tuple[float, float]:
        """One loop step: the backend's command (a_v_mps2, alpha_phi_radps2) now."""
        raise NotImplementedError

    def control_air(self, now_s: float, state: np.ndarray, air: AirState, dt_s: float
                    ) -> AirDemand:
        """One loop step of ``dt_s`` on an airframe with height: what the attitude
        controllers demand (``swarm_sitl.autopilots.air``)."""
        raise NotImplementedError

    def roll_loop(self, roll_cmd_rad: float, state: np.ndarray) -> float:
        """Roll angle -> roll rate -> roll acceleration (module doc)."""
        lim = self.limits.flight
        rate = _clip((_clip(roll_cmd_rad, lim.phi_max_rad) - float(state[3])) / self.roll_tc_s,
                     lim.w_max_radps)
        return self.rate_loop(rate, state)

    def rate_loop(self, rate_cmd_radps: float, state: np.ndarray) -> float:
        """Roll rate -> roll acceleration (module doc)."""
        lim = self.limits.flight
        rate = _clip(rate_cmd_radps, lim.w_max_radps)
        return _clip((rate - float(state[5])) / self.rate_tc_s, lim.alpha_phi_max_radps2)

    def throttle_accel(self, throttle: float) -> float:
        """The airframe's acceleration at ``throttle`` in [0, 1] (module doc)."""
        a_v_max = self.limits.flight.a_v_max_mps2
        return _clip((min(max(throttle, 0.0), 1.0) - 0.5) * 2 * a_v_max, a_v_max)

    def speed_hold(self, speed_mps: float, state: np.ndarray) -> float:
        """The autopilot's own airspeed control toward ``speed_mps``."""
        return _clip((speed_mps - float(state[4])) / self.speed_tc_s,
                     self.limits.flight.a_v_max_mps2)

    def loiter_roll(self, centre: tuple[float, float], radius_m: float,
                    state: np.ndarray) -> float:
        """The bank (rad) that flies a clockwise circle of ``radius_m`` round ``centre``."""
        x, y, psi, _, v = (float(s) for s in state[:5])
        dx, dy = centre[0] - x, centre[1] - y
        dist = math.hypot(dx, dy)
        to_centre = math.atan2(dy, dx)
        course = to_centre + math.pi / 2 - math.atan(2 * (dist - radius_m) / radius_m)
        err = float(wrap_angle(course - psi))
        ccw_rate = -v / radius_m + err  # 1/s on the course error
        return _clip(math.atan(-ccw_rate * v / G_MPS2), self.limits.flight.phi_max_rad)

    # ------------------------------------------------------------------ outputs
    def heartbeat(self) -> mavlink.MAVLink_heartbeat_message:
        """HEARTBEAT with the current mode."""
        base = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
                | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
        return mavlink.MAVLink_heartbeat_message(
            type=mavlink.MAV_TYPE_FIXED_WING, autopilot=self.autopilot_type, base_mode=base,
            custom_mode=self.mode, system_status=mavlink.MAV_STATE_ACTIVE, mavlink_version=3)

    def telemetry(self, now_s: float, state: np.ndarray, throttle: float,
                  air: AirData | None = None) -> list[mavlink.MAVLink_message]:
        """The stream to the companion at ``now_s`` (module doc): ``air`` as the airframe
        computes it (height, pitch, climb, ground velocity), or the planar model's level
        flight at ``alt_rel_m`` above home."""
        x, y, psi, phi, v, w = (float(s) for s in state)
        ms = int(round(now_s * 1000)) & 0xFFFFFFFF
        yaw = float(wrap_angle(math.pi / 2 - psi))
        out: list[mavlink.MAVLink_message] = []
        if self._mode_changed or now_s - self._heartbeat_s >= 1.0 - _SLACK_S:
            self._heartbeat_s, self._mode_changed = now_s, False
            out.append(self.heartbeat())
        home = Home()
        home_alt = home.alt_m
        a = air if air is not None else AirData(
            home_alt + self.limits.alt_rel_m, 0.0, 0.0, yaw_rate_ned_radps(v, phi), 0.0, v,
            v * math.sin(psi), v * math.cos(psi), throttle)
        out += [
            mavlink.MAVLink_attitude_message(time_boot_ms=ms, roll=phi, pitch=a.pitch_rad,
                                             yaw=yaw, rollspeed=w,
                                             pitchspeed=a.pitchspeed_radps,
                                             yawspeed=a.yawspeed_radps),
            mavlink.MAVLink_local_position_ned_message(
                time_boot_ms=ms, x=y - self.origin_offset_m[1], y=x - self.origin_offset_m[0],
                z=-(a.alt_msl_m - home_alt), vx=a.v_north_mps,
                vy=a.v_east_mps, vz=-a.climb_mps),
            mavlink.MAVLink_vfr_hud_message(
                airspeed=v, groundspeed=a.groundspeed_mps, heading=int(math.degrees(yaw) % 360),
                throttle=int(round(100 * min(max(a.throttle, 0.0), 1.0))), alt=a.alt_msl_m,
                climb=a.climb_mps),
            self.global_position(ms, x, y, yaw, a, home),
        ]
        return out

    def global_position(self, ms: int, x: float, y: float, yaw: float, a: AirData,
                        home: Home) -> mavlink.MAVLink_global_position_int_message:
        """GLOBAL_POSITION_INT of local (x, y) round ``home`` (the flat-earth mapping)."""
        lat, lon = home.to_geodetic(x, y)
        return mavlink.MAVLink_global_position_int_message(
            time_boot_ms=ms, lat=round(lat * 1e7), lon=round(lon * 1e7),
            alt=round(a.alt_msl_m * 1000), relative_alt=round((a.alt_msl_m - home.alt_m) * 1000),
            vx=round(a.v_north_mps * 100), vy=round(a.v_east_mps * 100),
            vz=round(-a.climb_mps * 100), hdg=round(math.degrees(yaw) % 360 * 100) % 36000)

    def throttle_of(self, a_v_mps2: float) -> float:
        """The throttle (0..1) the airframe needs for ``a_v_mps2`` (telemetry only)."""
        return 0.5 + a_v_mps2 / (2 * self.limits.flight.a_v_max_mps2)
