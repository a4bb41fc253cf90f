"""The one place that touches pymavlink: the MAVLink 2 codec and signing; links by URL.

* :class:`MavCodec` encodes messages for one (system, component) with its own sequence
  counter, and :meth:`MavCodec.parse` splits a datagram into frames without ever raising on
  bad input: garbage runs, truncated frames, bad CRC, MAVLink 1 frames and unknown message
  ids are dropped and counted in :class:`ParseStats`. Each call is one datagram (UDP, one
  radio packet): bytes left over at its end are a truncated frame, never carried over.
  Both directions run from per-type layouts precomputed at import from pymavlink's own
  tables (field order, array lengths, CRC extra): the bytes are pymavlink's ``pack`` and
  the messages its ``decode`` exactly (a test holds every message of the dialect to it),
  without its generic per-frame work. Only frames pymavlink would accept are decoded so;
  any other goes through pymavlink's decode, so what is refused, and how it is counted,
  is pymavlink's judgement as before.
* :func:`open_link` picks a transport from a URL, like pymavlink's ``mavutil`` but with no
  module globals, no swallowed socket errors and a typed :class:`LinkTimeout`:

  ==========================  ========================================================
  ``udpin:HOST:PORT``         bind and listen; replies go to the last peer heard (with
                              ``vouched=``, the last one its owner vouched for), or,
                              with ``peer=``, the socket talks to that peer only
  ``udp:HOST:PORT``           same as ``udpin`` (mavutil's meaning)
  ``udpout:HOST:PORT``        send to HOST:PORT from ``bind_port`` (default ephemeral) and
                              hear only HOST:PORT (a connected socket)
  ``serial:DEV:BAUD``         raw tty through termios (thin; no flow control)
  ``tcp:HOST:PORT``           a TCP client stream (an autopilot's or MAVProxy's server)
  ``PATH.tlog``               read-only replay of a telemetry log
  ==========================  ========================================================

  The transports are in :mod:`follower_firmware.transport` (UDP, serial, TCP) and
  :mod:`follower_firmware.tlog` (replay, and :class:`TlogWriter` for pymavlink's log
  format); their names are importable from here too.

* Signing (MAVLink 2, the frame format and signature of pymavlink and the specification):
  a codec given a :class:`Signing` signs every frame it encodes and accepts only frames
  signed with the key of their source (one key, or keys per link: see :class:`Signing`),
  with a timestamp newer than the last one it accepted from that (link id, system id,
  component id) stream. Unsigned frames pass only where the caller allows them
  (``parse(..., allow_unsigned=True)``, the ground-station link's read-only requests); the
  caller tells signed from unsigned messages with :func:`is_signed`, and frames passed only
  to be relayed with :func:`is_relay_only`. Refused frames are counted by kind:
  ``unsigned``, ``bad_signature`` (wrong key or tampered), ``replayed`` (correctly signed,
  but with a timestamp not newer than the stream's, or a new stream over a minute old, or
  older than this codec's start), ``future_stamp`` (more than FUTURE_LIMIT_S ahead).
  pymavlink's ``check_signature`` (``pymavlink/dialects/v20/common.py``) records a stream's
  timestamp before it checks the signature, and moves its own clock to any timestamp it
  accepts; this codec changes no state on a refusal, and bounds the future. With a
  ``Signing.store``, a timestamp is reserved on disk before it is accepted, so no restart,
  however the last run ended, accepts it again.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from operator import attrgetter, itemgetter
from types import MappingProxyType
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from follower_firmware.framing import MAGIC_V1, MAGIC_V2, SIGNATURE_LEN, frame_length
from follower_firmware.signing import (
    FUTURE_LIMIT_S,
    STAMP_UNITS_PER_S,
    Signing,
    SigningKeys,
    StampStore,
)
from follower_firmware.tlog import TlogLink, TlogWriter
from follower_firmware.transport import (
    MAX_DATAGRAM_BYTES,
    MAX_FRAME_BYTES,
    Link,
    LinkError,
    LinkTimeout,
    SerialLink,
    TcpLink,
    UdpLink,
)

__all__ = [
    "AIR_LINK", "COMPANION_LINK", "GCS_LINK", "HOST_LINK", "MAGIC_V1", "MAGIC_V2",
    "MAX_DATAGRAM_BYTES", "MAX_FRAME_BYTES", "Link", "LinkError", "LinkTimeout", "MavCodec",
    "ParseStats", "SerialLink", "Signing", "TcpLink", "TlogLink", "TlogWriter", "UdpLink",
    "FUTURE_LIMIT_S", "STAMP_UNITS_PER_S", "StampStore", "frame_length", "is_relay_only",
    "is_signed", "mavlink", "open_link",
]

AIR_LINK, COMPANION_LINK, GCS_LINK, HOST_LINK = 0, 1, 2, 3
"""signing link ids this stack sends with (the firmware on the air, the leader process, a
ground station, a vehicle host's own frames to its companion)"""
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_SIGN_HEAD = struct.Struct("<BQ")


class _Layout(NamedTuple):
    """One message type's payload, precomputed from pymavlink's own tables: what its generated
    ``pack`` and the generic ``decode`` work out again for every frame."""

    msgtype: type[mavlink.MAVLink_message]
    crc_extra: int
    unpacker: struct.Struct
    get: Callable[[Any], tuple[Any, ...]]
    """the fields in wire order (char arrays as their raw bytes), as ``pack`` reads them;
    a tuple, also for a message of one field"""
    arrays: tuple[tuple[int, int], ...]
    """(index in ``get``'s tuple, length) of each numeric array field, which ``pack`` spreads
    into its elements"""
    pick: Callable[[tuple[Any, ...]], tuple[Any, ...]]
    """the constructor's arguments from the unpacked tuple: each argument's first item"""
    spans: tuple[tuple[int, int, int], ...]
    """(argument, start in the unpacked tuple, length) of each numeric array argument"""
    chars: tuple[int, ...]
    """the char arguments (bytes, their trailing NULs cut)"""


def _layout(cls: type[mavlink.MAVLink_message]) -> _Layout:
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    names, arrays = [], []
    for k, (name, n) in enumerate(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True)):
        chars = types[name] == "char" and n > 0
        names.append(f"_{name}_raw" if chars else name)
        if n and not chars:
            arrays.append((k, n))
    # decode's reordering: constructor argument i is wire field orders[i], which starts at
    # the sum of the lengths before it in the unpacked tuple
    starts = [sum(cls.lengths[:k]) for k in range(len(cls.lengths))]
    blank = cls.unpacker.unpack(bytes(cls.unpacker.size))
    firsts, spans, chars = [], [], []
    for arg, order in enumerate(cls.orders):
        start, n = starts[order], cls.lengths[order]
        firsts.append(start)
        if isinstance(blank[start], bytes):
            chars.append(arg)
        elif n > 1:
            spans.append((arg, start, n))
    return _Layout(cls, cls.crc_extra, cls.unpacker, _getter(attrgetter, names), tuple(arrays),
                   _getter(itemgetter, firsts), tuple(spans), tuple(chars))


def _getter(kind: Callable[..., Callable[[Any], Any]], keys: list[Any]
            ) -> Callable[[Any], tuple[Any, ...]]:
    """``attrgetter`` or ``itemgetter`` of these keys, returning a tuple for one key too."""
    if len(keys) > 1:
        return kind(*keys)
    one = kind(keys[0])
    return lambda obj: (one(obj),)


_LAYOUTS: Mapping[int, _Layout] = MappingProxyType(
    {msg_id: _layout(cls) for msg_id, cls in mavlink.mavlink_map.items()})
"""message id -> its layout, for every message of the dialect"""


def _crc(buf: bytearray, crc_extra: int) -> int:
    """The frame checksum of ``buf`` (a copy of the frame after its magic byte, up to the
    CRC; it gets the extra byte appended), as pymavlink computes it."""
    buf.append(crc_extra)
    if mavlink.mcrf4xx is not None:  # pymavlink's own choice: fastcrc when installed
        return int(mavlink.mcrf4xx(buf, 0xFFFF))
    return int(mavlink.x25crc(buf).crc)



@dataclass
class ParseStats:
    """What :meth:`MavCodec.parse` dropped, by kind, and how many frames were good."""

    frames_ok: int = 0
    garbage_runs: int = 0
    """runs of bytes that start no frame (each run of bad bytes counts once, by the kind of
    its first failure: garbage, truncated, bad CRC or bad header)"""
    truncated: int = 0
    bad_crc: int = 0
    bad_header: int = 0
    """unknown incompat flags or an undecodable payload"""
    mavlink1: int = 0
    unknown_msgid: int = 0
    oversize: int = 0
    """datagrams longer than MAX_DATAGRAM_BYTES, dropped unread"""
    unsigned: int = 0
    """unsigned MAVLink 2 frames where only signed ones are accepted"""
    bad_signature: int = 0
    """signed with another key, or altered after signing"""
    replayed: int = 0
    """correctly signed, but not newer than its stream (a replay) or a stale new stream"""
    future_stamp: int = 0
    """correctly signed, but stamped more than FUTURE_LIMIT_S ahead of our clock"""

    @property
    def bad_packets(self) -> int:
        """Everything dropped, of any kind."""
        return sum(getattr(self, f.name) for f in fields(self) if f.name != "frames_ok")



def is_signed(msg: mavlink.MAVLink_message) -> bool:
    """Whether ``msg`` arrived with a signature that checked out."""
    return bool(msg.get_signed())


def is_relay_only(msg: mavlink.MAVLink_message) -> bool:
    """Whether ``msg`` passed unchecked, only to be relayed (see ``MavCodec.parse``)."""
    return bool(getattr(msg, "_relay_only", False))


class MavCodec:
    """MAVLink 2 encoder/decoder for one (system id, component id), optionally signing."""

    def __init__(self, sysid: int, compid: int, seq: int = 0, *,
                 signing: Signing | None = None) -> None:
        if not (0 <= sysid <= 255 and 0 <= compid <= 255):
            raise ValueError(f"sysid and compid must be in 0..255, got {sysid}, {compid}")
        self._mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._mav.seq = seq % 256
        self.stats = ParseStats()
        self._allow_unsigned = False
        self._frame_signed = False
        self._keys: SigningKeys | None = None
        self._relay = False
        self.relay_only = 0
        """frames passed unchecked, to be relayed: their source's key is not held here"""
        if signing is not None:
            self._keys = SigningKeys(signing, self._mav.signing)
            self._mav.signing.allow_unsigned_callback = self._unsigned_ok

    @property
    def signing(self) -> bool:
        """Whether this codec signs and checks signatures."""
        return self._mav.signing.secret_key is not None

    def replay_state(self) -> tuple[int, dict[tuple[int, int, int], int]]:
        """(last timestamp sent, accepted timestamps per stream), to persist across restarts."""
        sg = self._mav.signing
        return int(sg.timestamp), dict(sg.stream_timestamps)

    def _unsigned_ok(self, mav: object, msgid: int) -> bool:
        # pymavlink asks this for badly signed frames too: those never pass
        return self._allow_unsigned and not self._frame_signed

    @property
    def sysid(self) -> int:
        """System id stamped on encoded frames."""
        return int(self._mav.srcSystem)

    def encode(self, msg: mavlink.MAVLink_message, to: int | None = None) -> bytes:
        """Pack ``msg`` as one MAVLink 2 frame and advance the sequence number; signed with
        the key of target sysid ``to`` where keys are per link (``Signing.outgoing``).

        The bytes are exactly those of pymavlink's ``msg.pack`` (trailing zeros of the
        payload cut, CRC with the type's extra byte, signature of the key and the frame),
        built from the type's precomputed layout instead of pymavlink's generic steps; the
        message object itself is left as it was.
        """
        mav, lay = self._mav, _LAYOUTS[msg.get_msgId()]
        values: Sequence[Any] = lay.get(msg)
        if lay.arrays:
            spread: list[Any] = []
            at = 0
            for k, n in lay.arrays:
                spread += values[at:k]
                spread += values[k][:n]
                at = k + 1
            spread += values[at:]
            values = spread
        payload = lay.unpacker.pack(*values)
        size = max(len(payload.rstrip(b"\0")), 1)  # MAVLink 2 keeps at least one byte
        sg = mav.signing
        msg_id = lay.msgtype.id
        frame = bytearray(_HEADER_V2.pack(
            MAGIC_V2, size, mavlink.MAVLINK_IFLAG_SIGNED if self._keys is not None else 0, 0,
            mav.seq, mav.srcSystem, mav.srcComponent, msg_id & 0xFFFF, msg_id >> 16))
        frame += payload[:size]
        frame += _CRC.pack(_crc(frame[1:], lay.crc_extra))
        if self._keys is not None:
            h = self._keys.signer(to).copy()
            frame += _SIGN_HEAD.pack(sg.link_id, sg.timestamp)[:7]
            h.update(frame)
            frame += h.digest()[:6]
            sg.timestamp += 1
        mav.seq = (mav.seq + 1) % 256
        return bytes(frame)

    def parse(self, data: bytes | bytearray, allow_unsigned: bool = False,
              relay: bool = False) -> list[mavlink.MAVLink_message]:
        """Every good MAVLink 2 message in one datagram, in order; the rest is counted.

        ``msg.get_msgbuf()`` of each result is the exact frame as received (for relays).
        With signing, ``allow_unsigned`` lets unsigned MAVLink 2 frames through (the caller
        must then check :func:`is_signed` before acting on one); badly signed ones never pass.
        With keys per link, ``relay`` also lets through signed frames whose source's key is
        not held here, unchecked and marked (:func:`is_relay_only`): the caller may forward
        them, never act on them.
        """
        self._allow_unsigned = allow_unsigned
        self._relay = relay
        out: list[mavlink.MAVLink_message] = []
        st = self.stats
        if len(data) > MAX_DATAGRAM_BYTES:
            st.oversize += 1  # at O(1): a flood of big datagrams costs nothing to drop
            return out
        i, n = 0, len(data)
        run: str | None = None
        """the kind of the current run of bytes that start no frame, counted once per run"""
        while i < n:
            kind = None
            total = frame_length(data, i) if data[i] in (MAGIC_V1, MAGIC_V2) else None
            if data[i] not in (MAGIC_V1, MAGIC_V2):
                kind = "garbage_runs"
            elif total is None or i + total > n:
                kind = "truncated"
            else:
                got = self._decode(bytearray(data[i:i + total]))
                if isinstance(got, str):
                    kind = got
                elif got is _REFUSED:  # an intact, signed frame: skip all of it
                    i, run = i + total, None
                    continue
                elif data[i] == MAGIC_V1:
                    kind = "mavlink1"
                elif isinstance(got, mavlink.MAVLink_unknown):
                    kind = "unknown_msgid"  # pymavlink checks no CRC for these
                else:
                    i, run = i + total, None
                    st.frames_ok += 1
                    out.append(got)
                    continue
            if run is None:
                setattr(st, kind, getattr(st, kind) + 1)
                run = kind
            i += 1  # rescan: a real frame may start inside what looked like one
        return out

    def _decode(self, frame: bytearray) -> mavlink.MAVLink_message | str:
        """Decode one candidate frame: the message, _REFUSED (counted) for an intact frame
        that signing refuses, or the ParseStats field naming why it is not a frame."""
        v2 = frame[0] == MAGIC_V2
        if v2 and frame[2] & ~mavlink.MAVLINK_IFLAG_SIGNED:
            return "bad_header"
        signed = v2 and bool(frame[2] & mavlink.MAVLINK_IFLAG_SIGNED)
        self._frame_signed = signed
        if v2:
            good = self._accept(frame, signed)
            if isinstance(good, str):  # an intact frame signing refused: counted by kind
                setattr(self.stats, good, getattr(self.stats, good) + 1)
                return _REFUSED
            if good is not None:
                return good
        # Only frames the layouts cannot judge come here: MAVLink 1, unknown ids and bad
        # CRCs, which pymavlink's decode judges before it would look at a signature.
        try:
            msg: mavlink.MAVLink_message = self._mav.decode(frame)
        except mavlink.MAVError as err:
            if err.message == "Invalid signature":  # a MAVLink 1 frame where signing is on
                self.stats.mavlink1 += 1
                return _REFUSED
            return "bad_crc" if "CRC" in err.message else "bad_header"
        except (struct.error, IndexError, ValueError, TypeError, UnicodeDecodeError):
            # pymavlink raises these for some malformed payloads it does not wrap
            return "bad_header"
        return msg

    def _accept(self, frame: bytearray, signed: bool) -> mavlink.MAVLink_message | str | None:
        """pymavlink's decode of a MAVLink 2 frame from the type's layout: the message, with
        the signing streams updated; the ParseStats field of a refusal when signing refuses
        the intact frame; None for an unknown id or a bad CRC, which pymavlink's own decode
        then judges and counts unchanged."""
        lay = _LAYOUTS.get(frame[7] | frame[8] << 8 | frame[9] << 16)
        if lay is None:
            return None
        end = len(frame) - 2 - (SIGNATURE_LEN if signed else 0)
        crc = frame[end] | frame[end + 1] << 8
        if _crc(frame[1:end], lay.crc_extra) != crc:
            return None
        sg = self._mav.signing
        keys = self._keys
        keyed = keys is not None
        relay_only = False
        if keys is not None:
            if signed:
                hasher = keys.source_key(frame)
                if hasher is None:
                    if not self._relay:
                        return "bad_signature"  # nobody we hold a key for signed it
                    relay_only = True
                    self.relay_only += 1
                else:
                    verdict = keys.check(frame, hasher)
                    if verdict == "bad_signature" and self._relay and keys.per_link:
                        # keys per link: the leader's frames for another UAV carry its key
                        relay_only = True
                        self.relay_only += 1
                    elif verdict is not None:
                        return verdict
            elif not self._allow_unsigned:
                return "unsigned"
        if signed:
            sg.sig_count += 1
        short = lay.unpacker.size - (end - 10)
        if short > 0:  # MAVLink 2 cut the payload's trailing zeros: put them back
            t = lay.unpacker.unpack(frame[10:end] + bytes(short))
        else:  # a longer payload's extra bytes (a newer dialect's fields) are ignored
            t = lay.unpacker.unpack_from(frame, 10)
        args = list(lay.pick(t))
        for arg, at, n in lay.spans:
            args[arg] = list(t[at:at + n])
        for arg in lay.chars:
            args[arg] = args[arg].rstrip(b"\0")
        msg = lay.msgtype(*args)
        msg._signed = signed and keyed and not relay_only
        if relay_only:  # only then: otherwise the message is pymavlink's, to the attribute
            msg._relay_only = True
        if msg._signed:
            sg.goodsig_count += 1
            msg._link_id = frame[-13]
        msg._msgbuf = frame
        msg._payload = frame[6:end]  # sic: pymavlink's offset, for MAVLink 1 and 2 alike
        msg._crc = crc
        msg._header = mavlink.MAVLink_header(lay.msgtype.id, frame[2], frame[3], frame[1],
                                             frame[4], frame[5], frame[6])
        return msg


_REFUSED = mavlink.MAVLink_message(0, "REFUSED")
"""marker returned by MavCodec._decode for an intact frame that signing refused"""


def _host_port(url: str, rest: str) -> tuple[str, int]:
    host, sep, port = rest.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise LinkError(f"bad link URL {url!r}: expected SCHEME:HOST:PORT, "
                        "e.g. udpin:127.0.0.1:14550")
    return host, int(port)


def open_link(url: str, *, peer: tuple[str, int] | None = None, bind_port: int = 0,
              vouched: bool = False) -> Link:
    """Open the transport ``url`` names (see the module docstring for the forms).

    ``peer`` fixes a udpin link's only peer; ``bind_port`` is a udpout link's local port;
    ``vouched`` makes a plain udpin link reply only to a sender its owner vouched for
    (:meth:`UdpLink.adopt`).
    """
    scheme, sep, rest = url.partition(":")
    if url.endswith(".tlog"):
        return TlogLink(url)
    if sep and scheme in ("udpin", "udp"):
        return UdpLink(url, *_host_port(url, rest), listen=True, peer=peer, vouched=vouched)
    if sep and scheme == "udpout":
        return UdpLink(url, *_host_port(url, rest), listen=False, bind_port=bind_port)
    if sep and scheme == "serial":
        dev, sep2, baud = rest.rpartition(":")
        if not sep2 or not dev or not baud.isdigit():
            raise LinkError(f"bad link URL {url!r}: expected serial:DEVICE:BAUD, "
                            "e.g. serial:/dev/ttyUSB0:57600")
        return SerialLink(url, dev, int(baud))
    if sep and scheme == "tcp":
        return TcpLink(url, *_host_port(url, rest))
    raise LinkError(f"bad link URL {url!r}: use udpin:HOST:PORT, udpout:HOST:PORT, "
                    "serial:DEVICE:BAUD, tcp:HOST:PORT or a path ending in .tlog")
