"""What the firmware answers a ground station, beyond telemetry.

* :class:`GroundStation`: one node's handling of ground-station (and companion) messages,
  from the checks (target ids, signed or read-only) to the answer; it reaches the node only
  through :class:`Vehicle` (the node's parameters, counters, telemetry and setpoints).

* Which requests only read (answered even unsigned; docs/design.md, "The threat model"):
  parameter reads and lists, mission downloads (home alone: ``follower_firmware.mission``),
  heartbeats, TIMESYNC, MAVLink FTP (the parameter file only: ``follower_firmware.ftp``),
  and the commands that ask for a message
  (``MAV_CMD_REQUEST_MESSAGE``, ``GET_HOME_POSITION``, ``GET_MESSAGE_INTERVAL``,
  ``REQUEST_AUTOPILOT_CAPABILITIES``). Everything else writes and must be signed, also
  ``REQUEST_DATA_STREAM``: it sets stream rates.
* :class:`Speaker`: STATUSTEXT with the whole text (chunked past 50 characters), and a
  refusal said once: the same reason again within :data:`REFUSAL_QUIET_S` is answered (ack,
  PARAM_VALUE) but not repeated, so a ground station's retries (MAVProxy sends a PARAM_SET
  up to three times) show the reason once.
* :class:`MessageRates`: ``MAV_CMD_SET_MESSAGE_INTERVAL`` for the streamed messages
  (HEARTBEAT and :data:`~follower_firmware.telemetry.FAST_IDS` /
  :data:`~follower_firmware.telemetry.SLOW_IDS`): an interval in us, 0 for the default
  (HEARTBEAT 1 Hz, ``TELEM_HZ``, ``STATUS_HZ``), -1 to stop it; and the older
  ``REQUEST_DATA_STREAM`` for the groups of :data:`DATA_STREAMS` (a rate in Hz, 0 or
  ``start_stop`` 0 to stop them).
* :func:`mission_write_ack`: a mission, fence or rally upload is refused at once with a
  ``MISSION_ACK`` (``MAV_MISSION_UNSUPPORTED``) rather than left to time out: the follower
  flies the leader's setpoints and stores no mission. Clearing (``MISSION_CLEAR_ALL`` or a
  count of 0) is accepted: the mission is empty.
"""

from __future__ import annotations

import math
from typing import Protocol

from follower_firmware.ftp import ParamFtp
from follower_firmware.link import is_signed, mavlink
from follower_firmware.messages import VEHICLE_COMPID
from follower_firmware.mission import mission_count, mission_item
from follower_firmware.params import PARAM_ORDER, FirmwareParams, Home
from follower_firmware.telemetry import (
    FAST_IDS,
    SLOW_IDS,
    NodeCounters,
    autopilot_version,
    home_position,
    param_value,
    statustexts,
)

READ_FRAMES_PER_S = 200.0
"""answers to reads a node sends per second of simulation time at most (a parameter list is
24 frames): reads are answered unsigned, so a flood of them must cost bounded work and
telemetry; a read beyond the budget is dropped and counted (``reads_throttled``)"""
READ_BURST_FRAMES = 2.0 * len(PARAM_ORDER)
"""...after a burst of this many (two parameter lists at once)"""
REFUSAL_QUIET_S = 5.0
"""simulation seconds within which the same refusal is not said again"""
HEARTBEAT_PERIOD_S = 1.0
READ_ONLY = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "MISSION_REQUEST_LIST",
                       "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "HEARTBEAT",
                       "SYSTEM_TIME", "TIMESYNC", "FILE_TRANSFER_PROTOCOL"})
"""ground-station messages that change nothing on the vehicle (COMMAND_* is checked by
command)"""
ANSWERED_READS = READ_ONLY - {"HEARTBEAT", "SYSTEM_TIME", "MISSION_ACK"}
"""reads that get an answer: what :class:`ReadBudget` bounds"""
READ_COMMANDS = frozenset({mavlink.MAV_CMD_REQUEST_MESSAGE,
                           mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                           mavlink.MAV_CMD_GET_HOME_POSITION,
                           mavlink.MAV_CMD_GET_MESSAGE_INTERVAL})
MISSION_WRITES = frozenset({"MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT",
                            "MISSION_CLEAR_ALL", "MISSION_WRITE_PARTIAL_LIST"})
STREAMED = (mavlink.MAVLINK_MSG_ID_HEARTBEAT, *FAST_IDS, *SLOW_IDS)
"""messages sent periodically, whose interval a ground station may set"""
DATA_STREAMS = {
    mavlink.MAV_DATA_STREAM_ALL: (*FAST_IDS, *SLOW_IDS),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (mavlink.MAVLINK_MSG_ID_SYS_STATUS,
                                              mavlink.MAVLINK_MSG_ID_GPS_RAW_INT,
                                              mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    mavlink.MAV_DATA_STREAM_POSITION: (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                       mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    mavlink.MAV_DATA_STREAM_EXTRA3: (mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
                                     mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
                                     mavlink.MAVLINK_MSG_ID_WIND),
    mavlink.MAV_DATA_STREAM_EXTRA1: (mavlink.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA2: (mavlink.MAVLINK_MSG_ID_VFR_HUD,),
}
"""REQUEST_DATA_STREAM's stream id -> the streamed messages it sets, grouped as ArduPlane
groups them (``STREAM_*_msgs`` in ArduPlane/GCS_Mavlink.cpp: EXTENDED_STATUS has SYS_STATUS
and GPS_RAW, POSITION the global and local position, EXTRA1 ATTITUDE, EXTRA2 VFR_HUD, EXTRA3
SYSTEM_TIME, WIND and EKF_STATUS_REPORT; HEARTBEAT is in none: a ground station needs it to
see the vehicle)"""
SR_STREAMS = {"sr0_ext_stat_hz": mavlink.MAV_DATA_STREAM_EXTENDED_STATUS,
              "sr0_position_hz": mavlink.MAV_DATA_STREAM_POSITION,
              "sr0_extra1_hz": mavlink.MAV_DATA_STREAM_EXTRA1,
              "sr0_extra2_hz": mavlink.MAV_DATA_STREAM_EXTRA2,
              "sr0_extra3_hz": mavlink.MAV_DATA_STREAM_EXTRA3}
"""stream-rate parameter (ArduPilot's SR0_EXT_STAT, SR0_POSITION, SR0_EXTRA1..3, whose
table is libraries/GCS_MAVLink/GCS_MAVLink_Parameters.cpp) -> the stream it sets"""
SR_FIELD_OF = {msgid: name for name, stream in SR_STREAMS.items()
               for msgid in DATA_STREAMS[stream]}
"""streamed message id -> the stream-rate parameter that sets its rate"""
NO_MISSION = "refused mission upload: this firmware flies the leader's setpoints and " \
             "stores no mission"
SETPOINT_STEERED = "the leader's setpoints steer this vehicle in GUIDED; without them the " \
                   "failsafe timeline sets FBWB, then CIRCLE"


def is_read_only(msg: mavlink.MAVLink_message) -> bool:
    """Whether ``msg`` only asks for something (may be answered unsigned)."""
    kind = msg.get_type()
    return kind in READ_ONLY or (kind in ("COMMAND_LONG", "COMMAND_INT")
                                 and msg.command in READ_COMMANDS)


def describe(msg: mavlink.MAVLink_message) -> str:
    """A request in a refusal: its type, and the parameter or command it names."""
    kind = msg.get_type()
    if kind == "PARAM_SET":
        return f"PARAM_SET {msg.param_id}"
    if kind in ("COMMAND_LONG", "COMMAND_INT"):
        name = mavlink.enums["MAV_CMD"].get(msg.command)
        return f"{kind} {name.name.removeprefix('MAV_CMD_') if name else msg.command}"
    return str(kind)


class Speaker:
    """STATUSTEXT for the ground station: whole texts, chunk ids, refusals said once."""

    def __init__(self) -> None:
        self._next_id = 1
        self._last: tuple[str, float] | None = None
        """the last refusal said and when (simulation s)"""

    def say(self, text: str, severity: int) -> list[mavlink.MAVLink_message]:
        """The frames of ``text`` (one, or chunks with a fresh id)."""
        msgs = statustexts(text, severity, self._next_id)
        if len(msgs) > 1:
            self._next_id = self._next_id % 0xFFFF + 1
        return msgs

    def refuse(self, reason: str, now_s: float) -> list[mavlink.MAVLink_message]:
        """A refusal's frames, or none when the same one was said within REFUSAL_QUIET_S."""
        if self._last is not None and self._last[0] == reason \
                and now_s - self._last[1] < REFUSAL_QUIET_S:
            return []
        self._last = (reason, now_s)
        return self.say(reason, mavlink.MAV_SEVERITY_WARNING)


class MessageRates:
    """Per-message stream intervals set by a ground station over the defaults."""

    def __init__(self) -> None:
        self._period_s: dict[int, float] = {}
        """message id -> period in simulation s (0: stopped)"""

    def period_s(self, msgid: int, default_s: float) -> float:
        """The period to stream ``msgid`` at (0 or less: not streamed)."""
        return self._period_s.get(msgid, default_s)

    def set_interval(self, msgid: int, interval_us: float, step_s: float = 0.0) -> int:
        """Apply a SET_MESSAGE_INTERVAL; returns the MAV_RESULT. An interval shorter than
        ``step_s`` (the firmware's update step, the fastest it can send) is denied rather
        than accepted and not honoured."""
        if msgid not in STREAMED:
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        if not math.isfinite(interval_us) or (interval_us < 0 and interval_us != -1):
            return int(mavlink.MAV_RESULT_DENIED)
        if 0 < interval_us < step_s * 1e6 * (1 - 1e-9):
            return int(mavlink.MAV_RESULT_DENIED)
        if interval_us == 0:
            self._period_s.pop(msgid, None)
        else:
            self._period_s[msgid] = max(interval_us, 0.0) / 1e6
        return int(mavlink.MAV_RESULT_ACCEPTED)

    def request_data_stream(self, stream_id: int, rate_hz: int, start: bool) -> None:
        """Apply a REQUEST_DATA_STREAM (no answer: the message has no ack); unknown streams
        change nothing."""
        period_s = 1.0 / rate_hz if start and rate_hz > 0 else 0.0
        for msgid in DATA_STREAMS.get(stream_id, ()):
            self._period_s[msgid] = period_s

    def interval_us(self, msgid: int, default_s: float) -> int:
        """MESSAGE_INTERVAL's value for ``msgid``: us, -1 when stopped."""
        period = self.period_s(msgid, default_s)
        return round(period * 1e6) if period > 0 else -1


def mission_write_ack(msg: mavlink.MAVLink_message, src: tuple[int, int], signed: bool
                      ) -> tuple[mavlink.MAVLink_message, str | None]:
    """(MISSION_ACK, reason to say or None) for a mission write from ``src``."""
    kind = msg.get_type()
    clears = kind == "MISSION_CLEAR_ALL" or (kind == "MISSION_COUNT" and msg.count == 0)
    if not signed:
        result, reason = mavlink.MAV_MISSION_DENIED, f"refused {describe(msg)}: unsigned"
    elif clears:
        result, reason = mavlink.MAV_MISSION_ACCEPTED, None
    elif kind in ("MISSION_ITEM", "MISSION_ITEM_INT") and msg.current == 2:
        result = mavlink.MAV_MISSION_UNSUPPORTED
        reason = f"refused guided waypoint: {SETPOINT_STEERED}"
    else:
        result, reason = mavlink.MAV_MISSION_UNSUPPORTED, NO_MISSION
    ack = mavlink.MAVLink_mission_ack_message(
        target_system=src[0], target_component=src[1], type=result,
        mission_type=getattr(msg, "mission_type", 0))
    return ack, reason


class Vehicle(Protocol):
    """What :class:`GroundStation` needs of the firmware node it answers for."""

    sysid: int
    params: FirmwareParams
    home: Home
    counters: NodeCounters

    def set_params(self, params: FirmwareParams) -> None:
        """Put ``params`` in force."""

    def send_gcs(self, msg: mavlink.MAVLink_message) -> None:
        """Queue ``msg`` for the ground station."""

    def message_now(self, msgid: int, now_s: float) -> mavlink.MAVLink_message | None:
        """The message ``msgid`` as of now, for REQUEST_MESSAGE; None if not one we send."""

    def default_period_s(self, msgid: int) -> float:
        """The period a streamed message has unless a ground station set another."""

    def from_leader(self, msg: mavlink.MAVLink_message) -> bool:
        """Whether ``msg`` comes from the leader process's ids (counted when not)."""

    def apply_setpoint(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        """Fly the setpoint ``msg`` (unless stale, duplicate or invalid)."""


class ReadBudget:
    """A token bucket of answer frames on simulation time (:data:`READ_FRAMES_PER_S`)."""

    def __init__(self) -> None:
        self.frames = READ_BURST_FRAMES
        self.at_s: float | None = None

    def take(self, frames: int, now_s: float) -> bool:
        """Spend ``frames`` if the budget holds them now; whether it did."""
        if self.at_s is not None and now_s > self.at_s:
            self.frames = min(READ_BURST_FRAMES,
                              self.frames + (now_s - self.at_s) * READ_FRAMES_PER_S)
        self.at_s = now_s if self.at_s is None else max(self.at_s, now_s)
        if frames > self.frames:
            return False
        self.frames -= frames
        return True


class GroundStation:
    """One node's answers to ground-station messages: reads, checked writes, refusals said
    once, and the stream rates a ground station set."""

    def __init__(self, vehicle: Vehicle, signing: bool) -> None:
        self._v = vehicle
        self._signing = signing
        """whether unsigned writes are refused (a node without a key takes them all)"""
        self.rates = MessageRates()
        self.speaker = Speaker()
        self.ftp = ParamFtp()
        self.reads = ReadBudget()

    def say(self, msgs: list[mavlink.MAVLink_message]) -> None:
        """Queue STATUSTEXT frames (from :attr:`speaker`) for the ground station."""
        for msg in msgs:
            self._v.send_gcs(msg)

    def _refuse(self, reason: str, now_s: float) -> None:
        self.say(self.speaker.refuse(reason, now_s))

    def _may_change(self, msg: mavlink.MAVLink_message, src: tuple[int, int],
                    now_s: float) -> bool:
        """Whether a GCS message may be acted on; refuses (ack and reason) unsigned writes."""
        if not self._signing or is_signed(msg) or is_read_only(msg):
            return True
        self._v.counters.refused_unsigned += 1
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._ack(msg, src, mavlink.MAV_RESULT_DENIED)
        elif kind in MISSION_WRITES:
            self._v.send_gcs(mission_write_ack(msg, src, signed=False)[0])
        elif kind == "PARAM_SET" and msg.param_id in PARAM_ORDER:
            self._v.send_gcs(param_value(self._v.params, msg.param_id))
        self._refuse(f"refused {describe(msg)}: unsigned", now_s)
        return False

    def receive(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        """Act on one ground-station (or companion) message; answers go to ``send_gcs``."""
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self._v.sysid):
            self._v.counters.dropped_wrong_sysid += 1
            return
        if getattr(msg, "target_component", 0) not in (0, VEHICLE_COMPID):
            self._v.counters.ignored += 1  # for another component of this system
            return
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if not self._may_change(msg, src, now_s):
            return
        if kind in ANSWERED_READS and not self.reads.take(
                len(PARAM_ORDER) if kind == "PARAM_REQUEST_LIST" else 1, now_s):
            self._v.counters.reads_throttled += 1
            return
        if kind == "PARAM_REQUEST_LIST":
            for pid in PARAM_ORDER:
                self._v.send_gcs(param_value(self._v.params, pid))
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(msg)
        elif kind == "PARAM_SET":
            self._param_set(msg, now_s)
        elif kind == "MISSION_REQUEST_LIST":
            self._v.send_gcs(mission_count(msg, src))
        elif kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            for answer in mission_item(msg, src, self._v.home):
                self._v.send_gcs(answer)
        elif kind in MISSION_WRITES:
            ack, reason = mission_write_ack(msg, src, signed=True)
            self._v.send_gcs(ack)
            if reason is not None:
                self._refuse(reason, now_s)
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command_in(msg, src, now_s)
        elif kind == "REQUEST_DATA_STREAM":
            self.rates.request_data_stream(msg.req_stream_id, msg.req_message_rate,
                                            bool(msg.start_stop))
        elif kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request (a reply carries the answerer's time in tc1)
                self._v.send_gcs(mavlink.MAVLink_timesync_message(tc1=round(now_s * 1e9),
                                                              ts1=msg.ts1))
        elif kind == "FILE_TRANSFER_PROTOCOL":
            for answer in self.ftp.answer(msg, src, self._v.params):
                self._v.send_gcs(answer)
        elif kind == "SET_MODE":
            self._refuse(f"refused SET_MODE: {SETPOINT_STEERED}", now_s)
        elif kind == "SET_ATTITUDE_TARGET":
            if target == self._v.sysid and self._v.from_leader(msg):
                self._v.apply_setpoint(msg, now_s)
            elif target == self._v.sysid:
                self._refuse("refused setpoint: not from the leader", now_s)
            else:
                self._v.counters.dropped_wrong_sysid += 1
        else:
            self._v.counters.ignored += 1

    def _param_read(self, msg: mavlink.MAVLink_message) -> None:
        if 0 <= msg.param_index < len(PARAM_ORDER):
            pid = PARAM_ORDER[msg.param_index]
        elif msg.param_id in PARAM_ORDER:
            pid = msg.param_id
        else:
            self._v.counters.ignored += 1
            return
        self._v.send_gcs(param_value(self._v.params, pid))

    def _param_set(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        pid = msg.param_id
        if pid not in PARAM_ORDER:
            self._refuse(f"PARAM_SET: unknown parameter {pid}", now_s)
            return
        try:
            # The wire carries float32: take the decimal a user typed (7 significant digits)
            # rather than its binary neighbour, in the value and in any reason quoting it.
            self._v.set_params(self._v.params.with_param(pid, float(f"{msg.param_value:.7g}")))
        except ValueError as err:
            self._refuse(f"PARAM_SET {pid} rejected: {err}", now_s)
        # The answer carries the value now in force, whether or not the set was accepted.
        self._v.send_gcs(param_value(self._v.params, pid))

    def _ack(self, msg: mavlink.MAVLink_message, src: tuple[int, int], result: int) -> None:
        self._v.send_gcs(mavlink.MAVLink_command_ack_message(
            command=msg.command, result=result, progress=0, result_param2=0,
            target_system=src[0], target_component=src[1]))

    def _command_in(self, msg: mavlink.MAVLink_message, src: tuple[int, int],
                    now_s: float) -> None:
        cmd = msg.command
        # param1 is a float on the wire: NaN or inf must not reach int()
        msgid = int(msg.param1) if math.isfinite(msg.param1) else -1
        reply: mavlink.MAVLink_message | None = None
        result = mavlink.MAV_RESULT_UNSUPPORTED
        if cmd == mavlink.MAV_CMD_REQUEST_MESSAGE:
            reply = self._v.message_now(msgid, now_s)
        elif cmd == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            reply = autopilot_version(self._v.sysid)
        elif cmd == mavlink.MAV_CMD_GET_HOME_POSITION:
            reply = home_position(self._v.home, now_s)
        elif cmd == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL and msgid in STREAMED:
            reply = mavlink.MAVLink_message_interval_message(
                message_id=msgid, interval_us=self.rates.interval_us(msgid,
                                                                      self._v.default_period_s(msgid)))
        elif cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self.rates.set_interval(msgid, float(msg.param2),
                                             self._v.params.steer_floor_s)
        elif cmd in (mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_CMD_DO_SET_MODE):
            result = mavlink.MAV_RESULT_DENIED
            name = "DO_REPOSITION" if cmd == mavlink.MAV_CMD_DO_REPOSITION else "DO_SET_MODE"
            self._refuse(f"refused {name}: {SETPOINT_STEERED}", now_s)
        if reply is not None:
            result = mavlink.MAV_RESULT_ACCEPTED
        self._ack(msg, src, result)
        if reply is not None:
            self._v.send_gcs(reply)
