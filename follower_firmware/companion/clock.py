"""The signing clock of a companion: from its autopilot's GPS time, else TIMESYNC.

MAVLink 2 signing needs the swarm's clocks to agree: a receiver refuses a frame stamped
more than ``FUTURE_LIMIT_S`` (10 s) ahead of its clock, a new stream more than a minute
behind it, and anything stamped more than ``START_SLACK_S`` (2 s) before its own start
(:mod:`follower_firmware.signing`). A companion computer's system clock may be anything
(no RTC battery, no network time in the air), so before it builds a single codec the
companion sets the offset signing adds to it (:func:`~follower_firmware.signing.set_clock_offset`):

* **GPS time** where the autopilot has it: ``SYSTEM_TIME.time_unix_usec`` (ArduPilot sends
  its RTC there, set from GPS; 0 while it has none, ``GCS_Common.cpp send_system_time``), or
  ``GPS_RAW_INT.time_usec`` with a 3D fix, which the MAVLink definition lets be UNIX time or
  time since boot, told apart by magnitude (a UNIX time is after :data:`UNIX_MIN_US`). The
  wired port is trusted as the link that carries ``SETUP_SIGNING``: a frame there counts if
  it is unsigned (an autopilot without a key yet) or signed with the UAV's link key (the
  signature alone is checked: the timestamp window is what is being set). The serial delay
  (a few ms) is left in.
* **TIMESYNC with the leader** otherwise: the companion broadcasts ``TIMESYNC(tc1 = 0, ts1 =
  a fresh nonce)`` on the radio, signed with its link key; the leader's companion answers
  ``TIMESYNC(tc1 = its clock in ns, ts1 = the nonce)`` signed with the same key (the
  leader's companion holds every link key). The answer counts only if its signature checks
  with the link key, it comes from system 1 component 191, its ``ts1`` is the nonce sent
  (so a recorded answer is worthless), and it came back within :data:`MAX_RTT_S`; the
  offset puts the leader's time at the middle of the round trip (error at most half of it).
  One hop only: a follower out of the leader's range at start-up needs GPS time.
* The leader's companion is the swarm's reference when neither is there: its own system
  clock (``source = "system"``), which it says at start.
"""

from __future__ import annotations

import hashlib
import secrets
import time

from follower_firmware.framing import IFLAG_SIGNED, SIGNATURE_LEN
from follower_firmware.link import mavlink

UNIX_MIN_US = 1_420_070_400 * 1_000_000
"""2015-01-01 UTC (the MAVLink signing epoch) in microseconds: any UNIX time the swarm
meets is later, any time since boot far smaller"""
MAX_RTT_S = 1.0
"""a TIMESYNC answer later than this is not used: its offset would be off by up to half"""
SOURCES = ("auto", "gps", "timesync", "system")


class ClockError(RuntimeError):
    """No clock source answered in time."""


def signature_ok(frame: bytes, key: bytes) -> bool:
    """Whether ``frame`` is a signed MAVLink 2 frame whose signature checks with ``key``
    (the SHA-256 of key and frame, first 6 bytes; the timestamp is not judged here)."""
    if len(frame) < 12 + SIGNATURE_LEN or frame[0] != 0xFD or not frame[2] & IFLAG_SIGNED:
        return False
    return hashlib.sha256(key + frame[:-6]).digest()[:6] == frame[-6:]


def trusted_on_port(frame: bytes, key: bytes | None) -> bool:
    """Whether a frame on the wired autopilot port may set the clock: unsigned, or signed
    with the UAV's link key (``key`` None: unsigned swarm, everything counts)."""
    if key is None or len(frame) < 3 or frame[0] != 0xFD or not frame[2] & IFLAG_SIGNED:
        return True
    return signature_ok(frame, key)


def gps_unix_s(msg: mavlink.MAVLink_message) -> float | None:
    """The UNIX time (s) an autopilot's SYSTEM_TIME or GPS_RAW_INT carries, None if none."""
    kind = msg.get_type()
    if kind == "SYSTEM_TIME" and msg.time_unix_usec >= UNIX_MIN_US:
        return float(msg.time_unix_usec) / 1e6
    if (kind == "GPS_RAW_INT" and msg.fix_type >= mavlink.GPS_FIX_TYPE_3D_FIX
            and msg.time_usec >= UNIX_MIN_US):
        return float(msg.time_usec) / 1e6
    return None


def offset_from_gps(gps_s: float, system_s: float) -> float:
    """The offset that puts this machine's clock (``system_s`` when GPS said ``gps_s``) on
    GPS time."""
    return gps_s - system_s


class TimesyncProbe:
    """One companion's TIMESYNC exchanges with the leader (module doc)."""

    def __init__(self) -> None:
        self.nonce_ns = 0
        """the pending request's nonce (0: none pending)"""
        self.sent_s = 0.0
        """monotonic time the pending request went out"""

    def request(self) -> mavlink.MAVLink_message:
        """A new request: a fresh nonce (random, so no answer to an older one can match)."""
        self.nonce_ns = secrets.randbits(62) | 1
        self.sent_s = time.monotonic()
        return mavlink.MAVLink_timesync_message(tc1=0, ts1=self.nonce_ns)

    def answer(self, msg: mavlink.MAVLink_message, now_mono_s: float,
               system_s: float) -> float | None:
        """The offset an answer gives (the leader's time minus this clock, mid-round-trip),
        None when it is not the answer to the pending request or came too late.
        ``system_s`` is this machine's clock at ``now_mono_s``."""
        if msg.get_type() != "TIMESYNC" or msg.tc1 == 0 or msg.ts1 != self.nonce_ns \
                or self.nonce_ns == 0:
            return None
        rtt = now_mono_s - self.sent_s
        if not 0 <= rtt <= MAX_RTT_S:
            return None
        self.nonce_ns = 0  # one answer per request
        return float(msg.tc1) / 1e9 - (system_s - rtt / 2)


def timesync_reply(request: mavlink.MAVLink_message, wall_s: float
                   ) -> mavlink.MAVLink_message | None:
    """The leader's answer to a request (None if it is not one): our time, its nonce."""
    if request.get_type() != "TIMESYNC" or request.tc1 != 0 or request.ts1 == 0:
        return None
    return mavlink.MAVLink_timesync_message(tc1=int(wall_s * 1e9), ts1=request.ts1)
