"""Ground-station messages built from the vehicle's state, mode, counters and params.

Rates (simulation time), scheduled by the node: HEARTBEAT 1 Hz; GLOBAL_POSITION_INT,
ATTITUDE, VFR_HUD and LOCAL_POSITION_NED at ``TELEM_HZ`` (default 4); SYS_STATUS, GPS_RAW_INT,
HOME_POSITION, EXTENDED_SYS_STATE and SYSTEM_TIME at ``STATUS_HZ`` (default 1), with
NAMED_VALUE_INT "HOP" (this node's protocol hop count to the leader, 99 when it has none);
STATUSTEXT on every mode change and every refusal. A signed
``MAV_CMD_SET_MESSAGE_INTERVAL`` overrides one message's rate.

Field mapping (world x east, y north, math heading psi counter-clockwise from east):

* HEARTBEAT: type MAV_TYPE_FIXED_WING, autopilot MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode =
  the :class:`~follower_firmware.failsafe.Mode` value (ArduPlane's mode numbers), base_mode
  as ArduPlane sets it: CUSTOM_MODE_ENABLED | SAFETY_ARMED | STABILIZE_ENABLED, and
  GUIDED_ENABLED in GUIDED and CIRCLE; system_status ACTIVE (CRITICAL in failsafe).
* GLOBAL_POSITION_INT: lat/lon from :meth:`Home.to_geodetic`, alt = home alt + ALT_REL_M,
  vx north = v sin(psi), vy east = v cos(psi) (cm/s), hdg = NED heading (cdeg).
* ATTITUDE: roll = phi, pitch 0, yaw = wrap(pi/2 - psi), rollspeed = w.
* VFR_HUD: air/ground speed = v, heading in degrees, throttle = the thrust mapping of the
  commanded a_v in percent.
* An airframe simulation (the jsbsim backend) hands :class:`AirData` instead: altitude,
  vertical speed and climb, pitch and its rate, yaw rate, ground speed and velocity, and
  throttle are then the airframe's (roll, heading, airspeed, position come from its state).
* SYS_STATUS: drop_rate_comm = bad / (good + bad) frames received, in c%; errors_comm = bad
  packets (all kinds, see :class:`NodeCounters`); errors_count1 = packets dropped (valid but
  not deliverable: no route, wrong system id, loop, unexpected type); errors_count2 =
  rejected setpoints (NaN/inf/huge); errors_count3 = MAVLink 1 frames; errors_count4 =
  failsafe events. The battery is simulated (``follower_firmware.ground_extras``). The
  geofence health bit is set (no fence, so never breached), as ArduPilot sets it, so a
  ground station reports no breach.
* GPS_RAW_INT: 3D fix, 12 satellites, eph/epv 100 (1.0), vel and cog from v and heading.
* HOME_POSITION: the :class:`Home` (local origin x = y = z = 0, ground altitude), no
  approach vector. EXTENDED_SYS_STATE: not a VTOL, in air (the SITL starts airborne).
* STATUSTEXT: a text longer than the 50-character field goes in chunks of 50 with one
  nonzero ``id`` and ``chunk_seq`` 0, 1, ... (MAVLink 2); a text of exactly a multiple of 50
  ends with an empty chunk, so a receiver knows it is whole.
* FILE_TRANSFER_PROTOCOL: ``follower_firmware.ftp`` serves the parameter file; every other
  request is answered with a NAK (:func:`ftp_nak`): ``FileNotFound`` for an operation on a
  path, ``InvalidSession`` for one on a session.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from follower_firmware import ground_extras
from follower_firmware.failsafe import Mode
from follower_firmware.link import ParseStats, mavlink
from follower_firmware.messages import thrust_of
from follower_firmware.params import PARAM_ORDER, FirmwareParams, Home
from follower_firmware.swarm import wrap_angle, yaw_rate_ned_radps

FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255  # 0.1.0 official
_U16 = 65535
_SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_GPS
            | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
            | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
"""what the simulated vehicle has, each healthy: its inertial sensors, compass and GPS (the
simulation's truth), its state estimate (AHRS), the simulated battery, and pre-arm checks
passed (it flies from the start)"""
_HEALTH = _SENSORS | mavlink.MAV_SYS_STATUS_GEOFENCE
STATUSTEXT_LEN = 50
FAST_IDS = (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_ATTITUDE,
            mavlink.MAVLINK_MSG_ID_VFR_HUD, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
"""what :func:`fast_telemetry` builds, in order (default rate ``TELEM_HZ``)"""
SLOW_IDS = (mavlink.MAVLINK_MSG_ID_SYS_STATUS, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
            mavlink.MAVLINK_MSG_ID_NAMED_VALUE_INT, mavlink.MAVLINK_MSG_ID_HOME_POSITION,
            mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
            mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT, mavlink.MAVLINK_MSG_ID_WIND)
"""what :func:`slow_telemetry` builds, in order (default rate ``STATUS_HZ``; WIND only when
the wind is known)"""
_FTP_PATH_OPS = frozenset({3, 4, 6, 8, 9, 10, 11, 12, 13, 14, 16})
"""FTP opcodes that name a path (list, open, create, remove, rename, CRC...)"""
_FTP_NAK = 129
_FTP_ERR_INVALID_SESSION, _FTP_ERR_FILE_NOT_FOUND = 4, 10
_CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                 | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                 | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                 | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                 | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
                 | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                 | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                 | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                 | mavlink.MAV_PROTOCOL_CAPABILITY_FTP)
"""what AUTOPILOT_VERSION advertises, each one answered: MAVLink 2, float parameters, the
leader's attitude targets, mission downloads as int and float items (home), COMMAND_INT as
COMMAND_LONG, fence and rally downloads (empty), and FTP: the parameter file is served
(``follower_firmware.ftp``)."""


@dataclass
class NodeCounters:
    """What a node received, relayed, dropped and rejected."""

    parse: ParseStats = field(default_factory=ParseStats)
    """frames: good and malformed (garbage, truncated, bad CRC, MAVLink 1, unknown id)"""
    bad_envelopes: int = 0
    """air packets whose envelope did not parse"""
    rejected_setpoints: int = 0
    """setpoints for this vehicle with NaN, infinite or huge values"""
    rejected_states: int = 0
    """uplink states reaching the root with NaN or infinite values"""
    refused_unsigned: int = 0
    """unsigned ground-station writes (PARAM_SET, setpoints, commands) refused"""
    refused_source: int = 0
    """setpoints from anyone but the leader process's system and component id"""
    setpoints_applied: int = 0
    stale_setpoints: int = 0
    """setpoints older than the one held (reordered by the radio): never flown"""
    duplicate_setpoints: int = 0
    """the setpoint held, heard again (a radio duplicate): not re-applied"""
    overheard: int = 0
    """air packets addressed to another node (used only to learn the neighbour)"""
    relayed_up: int = 0
    relayed_down: int = 0
    uplink_delivered: int = 0
    """uplink states handed to the leader process (root node only)"""
    dropped_no_route: int = 0
    dropped_wrong_sysid: int = 0
    dropped_loop: int = 0
    dropped_unexpected: int = 0
    """valid air frames of a type the radio path does not carry"""
    failsafe_events: int = 0
    ignored: int = 0
    """valid GCS/companion frames this firmware does not act on (HEARTBEAT, SYSTEM_TIME,
    unknown parameters, other components...): not errors"""
    reads_throttled: int = 0
    """ground-station reads left unanswered: asked faster than ``gcs.READ_FRAMES_PER_S``"""

    @property
    def packets_ok(self) -> int:
        """Valid MAVLink 2 frames received."""
        return self.parse.frames_ok

    @property
    def bad_packets(self) -> int:
        """Malformed input of any kind, including rejected setpoint and state values."""
        return (self.parse.bad_packets + self.bad_envelopes + self.rejected_setpoints
                + self.rejected_states + self.refused_unsigned + self.refused_source)

    @property
    def packets_dropped(self) -> int:
        """Valid frames that could not be delivered or used."""
        return (self.dropped_no_route + self.dropped_wrong_sysid + self.dropped_loop
                + self.dropped_unexpected)

    def summary(self) -> dict[str, int]:
        """Flat dict for JSON run summaries."""
        out = {k: int(v) for k, v in vars(self).items() if isinstance(v, int)}
        out.update(packets_ok=self.packets_ok, bad_packets=self.bad_packets,
                   packets_dropped=self.packets_dropped, mavlink1=self.parse.mavlink1,
                   bad_crc=self.parse.bad_crc, truncated=self.parse.truncated,
                   garbage_runs=self.parse.garbage_runs, unsigned=self.parse.unsigned,
                   bad_signature=self.parse.bad_signature, replayed=self.parse.replayed,
                   future_stamp=self.parse.future_stamp,
                   bad_header=self.parse.bad_header, unknown_msgid=self.parse.unknown_msgid)
        return out


def _ms(now_s: float) -> int:
    return int(now_s * 1000) & 0xFFFFFFFF


def _heading_cdeg(psi_rad: float) -> int:
    return int(round(math.degrees(math.pi / 2 - psi_rad) * 100)) % 36000


def heartbeat(mode: Mode) -> mavlink.MAVLink_message:
    """HEARTBEAT as ArduPlane sends it, with the mode in custom_mode."""
    base = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED)
    if mode in (Mode.GUIDED, Mode.CIRCLE):
        base |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    status = mavlink.MAV_STATE_ACTIVE if mode == Mode.GUIDED else mavlink.MAV_STATE_CRITICAL
    return mavlink.MAVLink_heartbeat_message(
        type=mavlink.MAV_TYPE_FIXED_WING, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode=base, custom_mode=int(mode), system_status=status, mavlink_version=3)


def statustexts(text: str, severity: int, text_id: int) -> list[mavlink.MAVLink_message]:
    """STATUSTEXT frames carrying all of ``text``: one if it fits in 50 characters, else
    chunks sharing the nonzero ``text_id`` (1..65535), the last one shorter than 50."""
    raw = text.encode("ascii", "replace")
    if len(raw) <= STATUSTEXT_LEN:
        return [mavlink.MAVLink_statustext_message(severity=severity, text=raw)]
    if not 1 <= text_id <= 0xFFFF:
        raise ValueError(f"a chunked STATUSTEXT needs an id in 1..65535, got {text_id}")
    # a last chunk of exactly 50 would leave the receiver waiting for more: end with ""
    pieces = [raw[k:k + STATUSTEXT_LEN] for k in range(0, len(raw) + 1, STATUSTEXT_LEN)]
    if len(pieces) > 256:
        raise ValueError(f"STATUSTEXT of {len(raw)} characters needs more than 256 chunks")
    return [mavlink.MAVLink_statustext_message(severity=severity, text=piece, id=text_id,
                                               chunk_seq=k) for k, piece in enumerate(pieces)]


class AirData(NamedTuple):
    """What an airframe simulation (JSBSim) computes beyond the planar state, for telemetry."""

    alt_msl_m: float
    pitch_rad: float
    pitchspeed_radps: float
    yawspeed_radps: float
    """NED yaw (heading) rate"""
    climb_mps: float
    groundspeed_mps: float
    v_north_mps: float
    v_east_mps: float
    throttle: float
    """motor command in [0, 1]"""


def planar_air_data(state: np.ndarray, command: tuple[float, float], params: FirmwareParams,
                    home: Home) -> AirData:
    """The AirData the planar model implies: level at ``ALT_REL_M``, no wind, the thrust
    mapping of the commanded a_v."""
    psi, phi, v = float(state[2]), float(state[3]), float(state[4])
    return AirData(home.alt_m + params.alt_rel_m, 0.0, 0.0, yaw_rate_ned_radps(v, phi), 0.0, v,
                   v * math.sin(psi), v * math.cos(psi), thrust_of(command[0], params))


def fast_telemetry(now_s: float, state: np.ndarray, command: tuple[float, float],
                   params: FirmwareParams, home: Home,
                   air: AirData | None = None) -> list[mavlink.MAVLink_message]:
    """GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD; ``air`` from the airframe if it has one."""
    x, y, psi, phi, v, w = (float(s) for s in state)
    a = air if air is not None else planar_air_data(state, command, params, home)
    lat, lon = home.to_geodetic(x, y)
    hdg = _heading_cdeg(psi)
    return [
        mavlink.MAVLink_global_position_int_message(
            time_boot_ms=_ms(now_s), lat=round(lat * 1e7), lon=round(lon * 1e7),
            alt=round(a.alt_msl_m * 1000), relative_alt=round((a.alt_msl_m - home.alt_m) * 1000),
            vx=round(a.v_north_mps * 100), vy=round(a.v_east_mps * 100),
            vz=round(-a.climb_mps * 100), hdg=hdg),
        mavlink.MAVLink_attitude_message(
            time_boot_ms=_ms(now_s), roll=phi, pitch=a.pitch_rad,
            yaw=wrap_angle(math.pi / 2 - psi), rollspeed=w, pitchspeed=a.pitchspeed_radps,
            yawspeed=a.yawspeed_radps),
        mavlink.MAVLink_vfr_hud_message(
            airspeed=v, groundspeed=a.groundspeed_mps, heading=hdg // 100,
            throttle=round(100 * a.throttle), alt=a.alt_msl_m, climb=a.climb_mps),
        ground_extras.local_position_ned(now_s, x, y, a.alt_msl_m - home.alt_m,
                                         a.v_north_mps, a.v_east_mps, a.climb_mps),
    ]


def slow_telemetry(now_s: float, state: np.ndarray, counters: NodeCounters,
                   params: FirmwareParams, home: Home, hop: int,
                   air: AirData | None = None, throttle: float = 0.0,
                   wind_xy_mps: tuple[float, float] | None = None
                   ) -> list[mavlink.MAVLink_message]:
    """SYS_STATUS (with the simulated battery at ``throttle``, or the airframe's), GPS_RAW_INT,
    the protocol hop count as NAMED_VALUE_INT "HOP", HOME_POSITION, EXTENDED_SYS_STATE,
    SYSTEM_TIME, EKF_STATUS_REPORT, and WIND if ``wind_xy_mps`` is known."""
    good, bad = counters.packets_ok, counters.bad_packets
    volts_mv, amps_ca, left_pct = ground_extras.battery(
        now_s, air.throttle if air is not None else throttle)
    drop_cpct = round(10000 * bad / (good + bad)) if good + bad else 0
    x, y, psi, v = float(state[0]), float(state[1]), float(state[2]), float(state[4])
    lat, lon = home.to_geodetic(x, y)
    return [
        mavlink.MAVLink_sys_status_message(
            onboard_control_sensors_present=_SENSORS, onboard_control_sensors_enabled=_SENSORS,
            onboard_control_sensors_health=_HEALTH, load=0, voltage_battery=volts_mv,
            current_battery=amps_ca, battery_remaining=left_pct,
            drop_rate_comm=min(drop_cpct, 10000),
            errors_comm=min(bad, _U16), errors_count1=min(counters.packets_dropped, _U16),
            errors_count2=min(counters.rejected_setpoints, _U16),
            errors_count3=min(counters.parse.mavlink1, _U16),
            errors_count4=min(counters.failsafe_events, _U16)),
        mavlink.MAVLink_gps_raw_int_message(
            time_usec=round(now_s * 1e6), fix_type=mavlink.GPS_FIX_TYPE_3D_FIX,
            lat=round(lat * 1e7), lon=round(lon * 1e7),
            alt=round((air.alt_msl_m if air is not None else home.alt_m + params.alt_rel_m)
                      * 1000), eph=100, epv=100,
            vel=round(v * 100), cog=_heading_cdeg(psi), satellites_visible=12),
        mavlink.MAVLink_named_value_int_message(time_boot_ms=_ms(now_s), name=b"HOP",
                                                value=int(hop)),
        home_position(home, now_s),
        mavlink.MAVLink_extended_sys_state_message(
            vtol_state=mavlink.MAV_VTOL_STATE_UNDEFINED,
            landed_state=mavlink.MAV_LANDED_STATE_IN_AIR),
        ground_extras.system_time(now_s),
        ground_extras.ekf_status_report(),
    ] + ([ground_extras.wind(wind_xy_mps)] if wind_xy_mps is not None else [])


def home_position(home: Home, now_s: float) -> mavlink.MAVLink_message:
    """HOME_POSITION: the local frame's origin on the ground."""
    return mavlink.MAVLink_home_position_message(
        latitude=round(home.lat_deg * 1e7), longitude=round(home.lon_deg * 1e7),
        altitude=round(home.alt_m * 1000), x=0.0, y=0.0, z=0.0, q=[1.0, 0.0, 0.0, 0.0],
        approach_x=0.0, approach_y=0.0, approach_z=0.0, time_usec=round(now_s * 1e6))


def ftp_nak(request: mavlink.MAVLink_message, src: tuple[int, int]) -> mavlink.MAVLink_message:
    """The NAK answering one FILE_TRANSFER_PROTOCOL request from ``src`` (sysid, compid)."""
    data = bytes(request.payload)
    seq, session, opcode = data[0] | data[1] << 8, data[2], data[3]
    err = _FTP_ERR_FILE_NOT_FOUND if opcode in _FTP_PATH_OPS else _FTP_ERR_INVALID_SESSION
    # header: seq+1 (u16), session, NAK, size 1, the request's opcode, burst 0, pad, offset 0
    reply = bytes([(seq + 1) & 0xFF, ((seq + 1) >> 8) & 0xFF, session, _FTP_NAK, 1, opcode,
                   0, 0, 0, 0, 0, 0, err])
    return mavlink.MAVLink_file_transfer_protocol_message(
        target_network=0, target_system=src[0], target_component=src[1],
        payload=list(reply.ljust(len(data), b"\0")))


def param_value(params: FirmwareParams, param_id: str) -> mavlink.MAVLink_message:
    """PARAM_VALUE for one parameter, with its index in :data:`PARAM_ORDER`."""
    return mavlink.MAVLink_param_value_message(
        param_id=param_id.encode("ascii"), param_value=params.value_of(param_id),
        param_type=mavlink.MAV_PARAM_TYPE_REAL32, param_count=len(PARAM_ORDER),
        param_index=PARAM_ORDER.index(param_id))


def autopilot_version(sysid: int) -> mavlink.MAVLink_message:
    """AUTOPILOT_VERSION: MAVLink 2, float params, SET_ATTITUDE_TARGET; uid = sysid."""
    return mavlink.MAVLink_autopilot_version_message(
        capabilities=_CAPABILITIES, flight_sw_version=FLIGHT_SW_VERSION,
        middleware_sw_version=0, os_sw_version=0, board_version=0,
        flight_custom_version=[0] * 8, middleware_custom_version=[0] * 8,
        os_custom_version=[0] * 8, vendor_id=0, product_id=0, uid=sysid)
