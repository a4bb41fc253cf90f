"""Wire formats: the air-link envelope, the uplink state message, and the setpoint mapping.

Air-link envelope (:func:`pack_air` / :func:`unpack_air`), 6 bytes then the payload::

    offset 0  2 bytes  b"SA"       magic
    offset 2  uint8    1           version
    offset 3  uint8    src_node    transmitting node index (sysid - 1), 0..5
    offset 4  uint8    next_hop    addressed node index, 255 = broadcast
    offset 5  uint8    hop         the transmitter's own hop count to the leader (99 = none)
    offset 6  ...      payload     one MAVLink 2 frame, byte-identical to what the origin sent

``hop`` is the field in which every transmission advertises its sender's hop count; relays
rewrite only the envelope, never the frame.

Uplink state: one standard ``ODOMETRY`` (#331) frame from the vehicle (sysid, component 1),
``frame_id = MAV_FRAME_LOCAL_NED``, ``child_frame_id = MAV_FRAME_BODY_FRD``. With the world
frame x east, y north and the math heading ``psi`` (counter-clockwise from east)::

    time_usec = round(time_s * 1e6)            sample time (simulation)
    x = y_m (north)     y = x_m (east)         z = -alt_rel_m
    q = quaternion(roll = phi_rad, pitch = 0, yaw = pi/2 - psi_rad)   (NED heading)
    vx = speed_mps (body forward)   vy = vz = 0
    rollspeed = w_radps   pitchspeed = 0   yawspeed = (g / v) tan(phi)  (derived, not decoded)
    pose_covariance[0] = velocity_covariance[0] = NaN  (unknown)
    estimator_type = MAV_ESTIMATOR_TYPE_AUTOPILOT, quality = 100

:func:`decode_state` inverts it; everything is float32 on the wire (positions to ~3e-5 m at
400 m; angles to ~1e-7 rad; psi comes back wrapped to [-pi, pi)).

Setpoint: ``SET_ATTITUDE_TARGET`` (#82) from the leader's companion (sysid 1, component
``MAV_COMP_ID_ONBOARD_COMPUTER``) to ``target_system`` = follower sysid, component 1::

    type_mask      = PITCH_RATE_IGNORE | YAW_RATE_IGNORE | ATTITUDE_IGNORE  (= 134)
    body_roll_rate = clip(w_now + alpha_phi * uplink_period_s, ±w_max)   roll rate at the end
                     of the decision step (rad/s): the roll-rate target
    thrust         = 0.5 + a_v / (2 a_v_max), in [0, 1]
    q              = (0, a_v_mps2, alpha_phi_radps2, v_end_mps): the commanded accelerations
                     and the speed target clip(v_now + a_v * uplink_period_s, v_min, v_max)
                     (0: none, fly a_v as it is). q is ignored by the ATTITUDE_IGNORE bit for
                     any standard consumer; this firmware reads it as "exact feed-forward"
                     when q[0] == 0 and the bit is set.

``w_now`` and ``v_now`` are the leader's estimate of the follower when the setpoint takes
effect; the firmware steers to the two targets over the period
(``follower_firmware.setpoint.steer``), so an error in that estimate does not carry on.

A setpoint without that form (e.g. from a ground-station tool) is flown from ``thrust`` and
``body_roll_rate`` alone: a_v = (thrust - 0.5) * 2 a_v_max, and the inner loop tracks the
roll rate. In lockstep the follower flies exactly ``float32(a_v), float32(alpha_phi)``.
"""

from __future__ import annotations

import math
import struct
from typing import NamedTuple

import numpy as np

from follower_firmware.link import MavCodec, mavlink
from follower_firmware.params import FirmwareParams
from follower_firmware.swarm import wrap_angle, yaw_rate_ned_radps

AIR_MAGIC = b"SA"
AIR_VERSION = 1
BROADCAST = 255
_AIR = struct.Struct("<2sBBBB")
SETPOINT_TYPE_MASK = (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                      | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
                      | mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
LEADER_COMPID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
VEHICLE_COMPID = 1


class AirPacket(NamedTuple):
    """One radio transmission: who sent it, to whom, the sender's hop, the unchanged frame."""

    src_node: int
    next_hop: int | None
    """addressed node index, or None for broadcast"""
    hop: int
    payload: bytes


class Setpoint(NamedTuple):
    """A decoded, validated setpoint for this vehicle."""

    a_v_mps2: float
    alpha_phi_radps2: float | None
    """None when the sender gave no exact form: track ``roll_rate_radps`` instead"""
    roll_rate_radps: float
    """the exact form's roll-rate target at the end of the period"""
    v_end_mps: float | None = None
    """the exact form's speed target at the end of the period (None: fly ``a_v_mps2``)"""


def pack_air(pkt: AirPacket) -> bytes:
    """Envelope ``pkt`` for the radio (layout in the module docstring)."""
    nxt = BROADCAST if pkt.next_hop is None else pkt.next_hop
    return _AIR.pack(AIR_MAGIC, AIR_VERSION, pkt.src_node, nxt, min(pkt.hop, 255)) + pkt.payload


def unpack_air(data: bytes) -> AirPacket:
    """Parse an envelope; ValueError if it is not one."""
    if len(data) < _AIR.size:
        raise ValueError(f"air packet too short ({len(data)} bytes)")
    magic, version, src, nxt, hop = _AIR.unpack_from(data)
    if magic != AIR_MAGIC or version != AIR_VERSION:
        raise ValueError("not an air-link envelope (bad magic or version)")
    return AirPacket(src, None if nxt == BROADCAST else nxt, hop, bytes(data[_AIR.size:]))


def _quat_roll_yaw(roll: float, yaw: float) -> list[float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cy, sr * cy, sr * sy, cr * sy]  # yaw * roll (pitch 0), Hamilton


def _roll_yaw_of(q: list[float]) -> tuple[float, float]:
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, yaw


def state_message(state: np.ndarray, time_s: float, alt_rel_m: float
                  ) -> mavlink.MAVLink_odometry_message:
    """The ODOMETRY message carrying ``state`` (mapping in the module docstring)."""
    x, y, psi, phi, v, w = (float(s) for s in state)
    nan = float("nan")
    return mavlink.MAVLink_odometry_message(
        time_usec=round(time_s * 1e6), frame_id=mavlink.MAV_FRAME_LOCAL_NED,
        child_frame_id=mavlink.MAV_FRAME_BODY_FRD, x=y, y=x, z=-alt_rel_m,
        q=_quat_roll_yaw(phi, math.pi / 2 - psi), vx=v, vy=0.0, vz=0.0,
        rollspeed=w, pitchspeed=0.0, yawspeed=yaw_rate_ned_radps(v, phi),
        pose_covariance=[nan] + [0.0] * 20, velocity_covariance=[nan] + [0.0] * 20,
        reset_counter=0, estimator_type=mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT, quality=100)


def encode_state(sysid: int, state: np.ndarray, time_s: float, alt_rel_m: float = 100.0,
                 seq: int = 0) -> bytes:
    """One ODOMETRY frame from vehicle ``sysid`` (component 1) with sequence number ``seq``."""
    codec = MavCodec(sysid, VEHICLE_COMPID, seq)
    return codec.encode(state_message(state, time_s, alt_rel_m))


def state_from_message(msg: mavlink.MAVLink_message) -> tuple[int, np.ndarray, float]:
    """(sysid, state (6,) float64, time_s) of a decoded ODOMETRY; ValueError if not finite."""
    if msg.get_type() != "ODOMETRY":
        raise ValueError(f"not an uplink state: {msg.get_type()}")
    roll, yaw = _roll_yaw_of(msg.q)
    values = (float(msg.y), float(msg.x), wrap_angle(math.pi / 2 - yaw), roll, float(msg.vx),
              float(msg.rollspeed))
    if not all(map(math.isfinite, values)):
        raise ValueError(f"uplink state from sysid {msg.get_srcSystem()} is not finite")
    return msg.get_srcSystem(), np.array(values), msg.time_usec / 1e6


def decode_state(frame: bytes) -> tuple[int, np.ndarray, float]:
    """(sysid, state (6,), time_s) of one uplink ODOMETRY frame; ValueError if it is not one."""
    codec = MavCodec(0, 0)
    msgs = codec.parse(frame)
    if len(msgs) != 1:
        raise ValueError(f"expected one valid frame, got {len(msgs)} ({codec.stats})")
    return state_from_message(msgs[0])


def thrust_of(a_v_mps2: float, params: FirmwareParams) -> float:
    """The documented thrust mapping 0.5 + a_v / (2 a_v_max), in [0, 1]."""
    return min(max(0.5 + a_v_mps2 / (2 * params.a_v_max_mps2), 0.0), 1.0)


def setpoint_message(target_sysid: int, a_v_mps2: float, alpha_phi_radps2: float,
                     w_now_radps: float, params: FirmwareParams, time_boot_ms: int = 0,
                     v_end_mps: float = 0.0) -> mavlink.MAVLink_set_attitude_target_message:
    """The SET_ATTITUDE_TARGET for one follower (mapping in the module docstring);
    ``v_end_mps`` is the speed target (0: none)."""
    w_end = w_now_radps + alpha_phi_radps2 * params.uplink_period_s
    roll_rate = min(max(w_end, -params.w_max_radps), params.w_max_radps)
    return mavlink.MAVLink_set_attitude_target_message(
        time_boot_ms=int(time_boot_ms) & 0xFFFFFFFF, target_system=target_sysid,
        target_component=VEHICLE_COMPID, type_mask=SETPOINT_TYPE_MASK,
        q=[0.0, float(a_v_mps2), float(alpha_phi_radps2), float(v_end_mps)],
        body_roll_rate=roll_rate, body_pitch_rate=0.0, body_yaw_rate=0.0,
        thrust=thrust_of(a_v_mps2, params))


def encode_setpoint(target_sysid: int, a_v_mps2: float, alpha_phi_radps2: float,
                    w_now_radps: float, params: FirmwareParams, *, seq: int = 0,
                    time_boot_ms: int = 0, src_sysid: int = 1,
                    src_compid: int = LEADER_COMPID, v_end_mps: float = 0.0) -> bytes:
    """The frame the leader sends to command follower ``target_sysid``.

    Prefer one :class:`MavCodec` per sender and :func:`setpoint_message` when sending many,
    so sequence numbers advance; ``seq`` is for one-off frames.
    """
    codec = MavCodec(src_sysid, src_compid, seq)
    return codec.encode(setpoint_message(target_sysid, a_v_mps2, alpha_phi_radps2,
                                         w_now_radps, params, time_boot_ms, v_end_mps))


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def setpoint_from_message(msg: mavlink.MAVLink_set_attitude_target_message,
                          params: FirmwareParams) -> Setpoint | None:
    """Validate a SET_ATTITUDE_TARGET for this vehicle; None if it must be rejected.

    Rejected: any NaN/inf in the fields used, or a value beyond ``sp_reject_factor`` times
    its limit. Values beyond the limit but not that far are clipped to it.
    """
    k = params.sp_reject_factor
    roll_rate, thrust = float(msg.body_roll_rate), float(msg.thrust)
    exact = bool(msg.type_mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) \
        and msg.q[0] == 0.0
    if not _finite(roll_rate, thrust) or abs(roll_rate) > k * params.w_max_radps \
            or not -k <= thrust <= k:
        return None
    roll_rate = min(max(roll_rate, -params.w_max_radps), params.w_max_radps)
    if exact:
        a_v, alpha, v_end = float(msg.q[1]), float(msg.q[2]), float(msg.q[3])
        if not _finite(a_v, alpha, v_end) or abs(a_v) > k * params.a_v_max_mps2 \
                or abs(alpha) > k * params.alpha_phi_max_radps2 \
                or not 0.0 <= v_end <= k * params.v_cruise_mps:
            return None
        a_v = min(max(a_v, -params.a_v_max_mps2), params.a_v_max_mps2)
        alpha_c = min(max(alpha, -params.alpha_phi_max_radps2), params.alpha_phi_max_radps2)
        return Setpoint(a_v, alpha_c, roll_rate, v_end if v_end > 0 else None)
    a_v = (min(max(thrust, 0.0), 1.0) - 0.5) * 2 * params.a_v_max_mps2
    return Setpoint(a_v, None, roll_rate)
