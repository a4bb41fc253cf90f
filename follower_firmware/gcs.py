"""What the firmware answers a ground station, beyond telemetry: the pieces the node composes.

* Which requests only read (answered even unsigned, DESIGN.md section 9): parameter reads
  and lists, mission downloads (there is no mission: count 0), heartbeats, TIMESYNC, MAVLink
  FTP (always a NAK: nothing to read or write), and the commands that ask for a message
  (``MAV_CMD_REQUEST_MESSAGE``, ``GET_HOME_POSITION``, ``GET_MESSAGE_INTERVAL``,
  ``REQUEST_AUTOPILOT_CAPABILITIES``). Everything else writes and must be signed.
* :class:`Speaker`: STATUSTEXT with the whole text (chunked past 50 characters), and a
  refusal said once: the same reason again within :data:`REFUSAL_QUIET_S` is answered (ack,
  PARAM_VALUE) but not repeated, so a ground station's retries (MAVProxy sends a PARAM_SET
  up to three times) show the reason once.
* :class:`MessageRates`: ``MAV_CMD_SET_MESSAGE_INTERVAL`` for the streamed messages
  (HEARTBEAT and :data:`~follower_firmware.telemetry.FAST_IDS` /
  :data:`~follower_firmware.telemetry.SLOW_IDS`): an interval in us, 0 for the default
  (HEARTBEAT 1 Hz, ``TELEM_HZ``, ``STATUS_HZ``), -1 to stop it.
* :func:`mission_write_ack`: a mission, fence or rally upload is refused at once with a
  ``MISSION_ACK`` (``MAV_MISSION_UNSUPPORTED``) rather than left to time out: the follower
  flies the leader's setpoints and stores no mission. Clearing (``MISSION_CLEAR_ALL`` or a
  count of 0) is accepted: the mission is empty.
"""

from __future__ import annotations

import math

from follower_firmware.link import mavlink
from follower_firmware.telemetry import FAST_IDS, SLOW_IDS, statustexts

REFUSAL_QUIET_S = 5.0
"""simulation seconds within which the same refusal is not said again"""
HEARTBEAT_PERIOD_S = 1.0
READ_ONLY = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "MISSION_REQUEST_LIST",
                       "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "HEARTBEAT",
                       "SYSTEM_TIME", "REQUEST_DATA_STREAM", "TIMESYNC",
                       "FILE_TRANSFER_PROTOCOL"})
"""ground-station messages that change nothing on the vehicle (COMMAND_* is checked by
command)"""
READ_COMMANDS = frozenset({mavlink.MAV_CMD_REQUEST_MESSAGE,
                           mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                           mavlink.MAV_CMD_GET_HOME_POSITION,
                           mavlink.MAV_CMD_GET_MESSAGE_INTERVAL})
MISSION_WRITES = frozenset({"MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT",
                            "MISSION_CLEAR_ALL", "MISSION_WRITE_PARTIAL_LIST"})
STREAMED = (mavlink.MAVLINK_MSG_ID_HEARTBEAT, *FAST_IDS, *SLOW_IDS)
"""messages sent periodically, whose interval a ground station may set"""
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

    def set_interval(self, msgid: int, interval_us: float) -> int:
        """Apply a SET_MESSAGE_INTERVAL; returns the MAV_RESULT."""
        if msgid not in STREAMED:
            return int(mavlink.MAV_RESULT_UNSUPPORTED)
        if not math.isfinite(interval_us) or (interval_us < 0 and interval_us != -1):
            return int(mavlink.MAV_RESULT_DENIED)
        if interval_us == 0:
            self._period_s.pop(msgid, None)
        else:
            self._period_s[msgid] = max(interval_us, 0.0) / 1e6
        return int(mavlink.MAV_RESULT_ACCEPTED)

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
