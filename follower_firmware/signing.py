"""MAVLink 2 signing for one codec: which key signs and checks a frame, and the timestamps.

:class:`Signing` is what a codec is given: one key, or keys per link (the key of each source,
the ground key, the key of each target). :class:`SigningKeys` applies it to a frame on top of
pymavlink's signing state (``MAVLinkSigning``: the stream timestamps and our own clock), by
pymavlink's rules (``MAVLink.check_signature`` in ``pymavlink/dialects/v20/common.py``: a
timestamp newer than its stream's, or a new stream at most a minute behind our clock; the
key's SHA-256 signature) and four of ours:

* a refusal changes no state (pymavlink records a stream's timestamp before it checks the
  signature, so one forged far-future frame would lock the real sender out);
* a timestamp more than FUTURE_LIMIT_S ahead of our clock is refused and moves no clock
  (pymavlink and the specification take any, and move our own clock to it);
* nothing stamped more than START_SLACK_S before our start passes, whatever replay state
  survived the last run;
* with a :class:`StampStore`, a timestamp is reserved on disk before it is accepted.

A sender's clock stays within RESYNC_S of the wall clock (pymavlink only adds one per
frame): the MAVLink signing guide defines the timestamp as time since 2015.
"""

from __future__ import annotations

import hashlib
import math
import struct
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

from follower_firmware.swarm import NUM_UAVS

SIGN_EPOCH_S = 1420070400  # 2015-01-01 UTC, the MAVLink signing epoch
STAMP_UNITS_PER_S = 100_000
"""signing timestamps count 10 us units"""
NEW_STREAM_MAX_AGE = 6000 * 1000
"""pymavlink's limit on how far behind our clock a new signing stream may start (1 min)"""
FUTURE_LIMIT_S = 10.0
"""how far ahead of this machine's clock a frame's signing timestamp may be: a key holder
whose clock is a day ahead could otherwise move every stream, and the clock each codec signs
with, a day ahead"""
RESYNC_S = 1.0
"""a sender's signing clock is put back on the wall clock once it lags it by this: a
long-running sender's timestamps would otherwise fall behind real time, below the floor a
restarted receiver sets"""
START_SLACK_S = 2.0
"""a receiver accepts nothing stamped more than this before its own start: frames recorded
in an earlier run are refused however that run ended and whatever replay state it left;
the slack covers a sender's lag (RESYNC_S) and the clocks' disagreement"""
_START_SLACK = int(START_SLACK_S * STAMP_UNITS_PER_S)
_RESYNC = int(RESYNC_S * STAMP_UNITS_PER_S)
_FUTURE = int(FUTURE_LIMIT_S * STAMP_UNITS_PER_S)
_SIGN_STAMP = struct.Struct("<IH")


class StampStore(Protocol):
    """Durable storage of the timestamps a codec may accept up to (see ``Signing.store``)."""

    reserve_s: float
    """how far beyond our clock one reservation reaches (seconds)"""

    def reserve(self, streams: Mapping[tuple[int, int, int], int]) -> None:
        """Store, durably, that no frame of these streams up to these timestamps may be
        accepted again after a restart; returns once it is on disk (or the failure is
        counted: the flight goes on)."""


@dataclass(frozen=True)
class Signing:
    """MAVLink 2 signing for one codec: its keys and the link id it sends with.

    With one key (``peers`` None) every frame is signed and checked with ``key``. With keys
    per link, a frame is checked with the key of its source: ``peers[(sysid, compid)]``, or
    ``ground`` for a source outside the swarm (a ground station); a frame whose source has
    no key here cannot be checked, and passes only to be relayed (``parse(relay=True)``).
    """

    key: bytes
    """the key frames are signed with (unless ``outgoing`` names another for the target)"""
    link_id: int = 0
    sent_stamp: int = 0
    """the last signing timestamp this sender used before a restart (0: none)"""
    streams: dict[tuple[int, int, int], int] | None = None
    """accepted timestamps per (link id, sysid, compid) before a restart"""
    store: StampStore | None = None
    """where the codec reserves the timestamps it is about to accept, durably, before it
    accepts them (``follower_firmware.keys.ReplayStore``); None keeps them in memory only"""
    peers: Mapping[tuple[int, int], bytes] | None = None
    """(sysid, compid) of a source -> the key its frames are checked with (keys per link)"""
    ground: bytes | None = None
    """the key of frames from outside the swarm (a ground station's); with ``peers``"""
    outgoing: Mapping[int, bytes] | None = None
    """target sysid -> the key a frame for it is signed with (the leader's, per follower)"""

    def __post_init__(self) -> None:
        if len(self.key) != 32:
            raise ValueError(f"a MAVLink 2 signing key is 32 bytes, got {len(self.key)}")
        if not 0 <= self.link_id <= 255:
            raise ValueError(f"link_id must be in 0..255, got {self.link_id}")


_clock_offset_s = 0.0
"""seconds added to this machine's clock for signing (a companion's GPS or TIMESYNC fix)"""


def set_clock_offset(offset_s: float) -> None:
    """Sign and check with the system clock plus ``offset_s`` from now on: a companion whose
    clock is off sets it from its autopilot's GPS time or the leader's TIMESYNC
    (``follower_firmware.companion.clock``) before it builds a codec."""
    global _clock_offset_s
    if not math.isfinite(offset_s):
        raise ValueError(f"clock offset must be finite, got {offset_s}")
    _clock_offset_s = float(offset_s)


def wall_time_s() -> float:
    """The UNIX time signing uses: the system clock plus the offset set for it."""
    return time.time() + _clock_offset_s


def stamp_now() -> int:
    """The MAVLink signing clock: 10 us units since 2015-01-01 UTC."""
    return int((wall_time_s() - SIGN_EPOCH_S) * STAMP_UNITS_PER_S)


class SigningKeys:
    """One codec's keys, applied to frames over pymavlink's signing state ``sg``."""

    def __init__(self, signing: Signing, sg: Any) -> None:
        self._sg = sg
        self.keyed = hashlib.sha256(signing.key)
        """sha256 already fed the key: a signature is a copy of it fed the frame"""
        self._peers = None if signing.peers is None else {
            src: hashlib.sha256(k) for src, k in signing.peers.items()}
        self._ground = None if signing.ground is None else hashlib.sha256(signing.ground)
        self._to = {t: hashlib.sha256(k) for t, k in (signing.outgoing or {}).items()}
        self._store = signing.store
        self._reserved: dict[tuple[int, int, int], int] = {}
        """per stream: the timestamp the store holds as accepted (frames up to it may pass
        without another write)"""
        sg.secret_key = signing.key
        sg.link_id = signing.link_id
        sg.sign_outgoing = True
        # Never reuse a timestamp, even when the wall clock went back since the restart.
        sg.timestamp = max(stamp_now(), signing.sent_stamp + 1)
        # Nothing recorded before this start passes: every stream starts at least at the
        # floor, whatever replay state survived (or did not) the last run.
        self.floor = stamp_now() - _START_SLACK
        sg.stream_timestamps = {k: max(v, self.floor)
                                for k, v in (signing.streams or {}).items()}

    @property
    def per_link(self) -> bool:
        """Whether frames are checked with their source's key (keys per link)."""
        return self._peers is not None

    def signer(self, to: int | None) -> Any:
        """The pre-keyed hash that signs a frame for target sysid ``to``; our clock steps
        back onto the wall clock when it lags it by RESYNC_S."""
        now = stamp_now()
        if now - self._sg.timestamp > _RESYNC:
            self._sg.timestamp = now
        return self.keyed if to is None else self._to.get(to, self.keyed)

    def source_key(self, frame: bytearray) -> Any:
        """The (pre-keyed) hash a signed frame is checked with: the one key, or with keys per
        link its source's, or the ground key for a source outside the swarm; None if no key
        here can check it."""
        if self._peers is None:
            return self.keyed
        got = self._peers.get((frame[5], frame[6]))
        if got is None and not 1 <= frame[5] <= NUM_UAVS:
            return self._ground
        return got

    def check(self, frame: bytearray, hasher: Any) -> str | None:
        """Judge a signed frame (see the module doc): None when accepted (its stream and our
        clock advance as pymavlink advances them), else the refusal's ParseStats field."""
        sg = self._sg
        h = hasher.copy()
        h.update(memoryview(frame)[:-6])
        if h.digest()[:6] != frame[-6:]:
            return "bad_signature"
        low, high = _SIGN_STAMP.unpack_from(frame, len(frame) - 12)
        stamp = low + (high << 32)
        if stamp > stamp_now() + _FUTURE:
            return "future_stamp"
        stream = (frame[-13], frame[5], frame[6])
        last = sg.stream_timestamps.get(stream)
        if last is not None:
            if stamp <= last:
                return "replayed"
        elif stamp + NEW_STREAM_MAX_AGE < sg.timestamp or stamp <= self.floor:
            return "replayed"
        if self._store is not None and stamp > self._reserved.get(stream, -1):
            self._reserve(stream, stamp)
        sg.stream_timestamps[stream] = stamp
        sg.timestamp = max(sg.timestamp, stamp)
        return None

    def _reserve(self, stream: tuple[int, int, int], stamp: int) -> None:
        """Reserve every stream reserve_s ahead of our clock (or of its latest timestamp, if
        later), this one from ``stamp``, before the frame is accepted: one write then covers
        the next reserve_s of every stream whose sender keeps time."""
        assert self._store is not None
        ahead = int(self._store.reserve_s * STAMP_UNITS_PER_S)
        now = stamp_now()
        streams = dict(self._sg.stream_timestamps)
        streams[stream] = stamp
        reserved = {k: max(v, now) + ahead for k, v in streams.items()}
        self._store.reserve(reserved)
        self._reserved = reserved
