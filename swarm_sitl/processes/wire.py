"""The simulator's own datagrams between the radio medium and the vehicle processes.

These never reach a ground station: they carry the air link (each air packet is the
firmware's ``pack_air`` envelope, unchanged) and, in lockstep, the clock. All integers are
little-endian. Layout, after a one-byte kind:

* ``STEP``   radio -> vehicle: seq u32, tick u32, now_s f64. Advance physics to ``now_s``
  (lockstep).
* ``SUB``    radio -> vehicle: seq u32, tick u32, now_s f64, first u8. Lockstep with radio delay:
  advance physics one substep to ``now_s`` (``first``: the step's first, draw its noise),
  then the firmware's periodic work; the command is latched for the next substep.
* ``ROUND``  radio -> vehicle: seq u32, tick u32, now_s f64, decide u8, then packets. Hear
  packets.
* ``FINISH`` radio -> vehicle: no body. Reply with counters, then exit.
* ``AIR``    either way (realtime): node u8, then packets: what ``node`` transmitted at one
  instant (to the radio), or what a vehicle hears of one such transmission burst.
* ``REPLY``  vehicle -> radio: seq u32, tick u32, node u8, state 6 x f64, then packets it
  transmits.
* ``TRUTH``  vehicle -> radio (realtime): node u8, now_s f64, state 6 x f64.
* ``COUNTERS`` vehicle -> radio: node u8, then a JSON object of firmware counters.
* ``HELLO``  vehicle -> radio: node u8. Sent until the radio's first message arrives.
* ``START``  radio -> vehicle (realtime): epoch f64, the ``time.monotonic()`` of sim time 0.
* ``FIX``    radio -> airframe (companion runs): no body. Every companion is on its port:
  the GPS fix, from which the airframes report their position.
* ``GO``     radio -> airframe (companion runs): epoch f64, as START: the leader's first
  setpoint is in the air, the airframes fly from the flight's time 0 on.
* ``LOST``   launcher or vehicle -> radio: reporter u8, subject u8, then the reason (UTF-8):
  the process ``subject`` (a node index, or :data:`LEADER_PROCESS`) died or hung. The
  launcher reports as :data:`LAUNCHER`; the leader's vehicle reports a silent leader process.

``seq`` numbers the radio's lockstep requests: a request not answered in time is asked again
with the same ``seq`` (a datagram lost to a full socket buffer, under a flood), the vehicle
answers a repeat with its reply again instead of acting twice, and the radio takes a reply
only for the ``seq`` it awaits, so a late answer to an earlier request is never taken for
a later one.

* ``SUMMARY`` radio -> launcher: the run summary as JSON (UTF-8), sent only when the radio
  could not write it (a full disk), so that the user still gets it.

"Packets" are a u16 count then, per packet, sender u8, length u16 and the bytes.
Malformed datagrams raise :class:`WireError`; the receiver counts and drops them.

On the socket (:class:`Channel`) every datagram starts with the run's 16-byte secret token
(``RunConfig.token``, in ``run.json``, mode 0600): a datagram without it comes from outside
the run and is dropped and counted as ``foreign``, before any decoding. A vehicle's socket is
also connected to the radio, so the kernel drops what anyone else sends it; the radio, which
serves six vehicles on one socket, checks that a datagram naming node i comes from vehicle
i's port.
"""

from __future__ import annotations

import hmac
import json
import socket
import struct
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import NamedTuple, TypeAlias

import numpy as np

from follower_firmware.transport import discard_queued

STEP, ROUND, FINISH, AIR, START, SUB = b"S", b"R", b"F", b"A", b"G", b"s"
REPLY, TRUTH, COUNTERS, HELLO, LOST = b"r", b"t", b"c", b"h", b"l"
SUMMARY = b"j"
FIX, GO = b"x", b"o"
LEADER_PROCESS = 6
"""a LOST subject: the leader process (subjects 0..5 are the vehicles' node indices)"""
LAUNCHER = 255
"""a LOST reporter: the launcher (reporters 0..5 are vehicles)"""
MAX_REASON_BYTES = 512
MAX_DATAGRAM = 65507
TOKEN_BYTES = 16
DRAIN_LIMIT = 4096
"""datagrams one :meth:`Channel.drain` takes at most, so a flood cannot hold it forever"""

_TICK = struct.Struct("<IId")
_ROUND = struct.Struct("<IIdB")
_REPLY = struct.Struct("<IIB6d")
_TRUTH = struct.Struct("<Bd6d")
_COUNT = struct.Struct("<H")
_EPOCH = struct.Struct("<d")
_PKT = struct.Struct("<BH")
_LOST = struct.Struct("<BB")


Counters: TypeAlias = dict[str, int | str]
"""a vehicle's COUNTERS: firmware and host counts by name, and the firmware's ``mode``"""


class WireError(ValueError):
    """A datagram that does not follow the layout above."""


class Message(NamedTuple):
    """A decoded datagram; fields unused by a kind are left at their defaults."""

    kind: bytes
    tick: int = 0
    now_s: float = 0.0
    node: int = 0
    decide: bool = False
    """ROUND: consult the leader process; SUB: the decision step's first substep"""
    state: tuple[float, ...] = ()
    packets: tuple[tuple[int, bytes], ...] = ()
    """(sender node, air packet bytes)"""
    counters: Counters | None = None
    subject: int = 0
    """LOST: the process that is gone"""
    text: str = ""
    """LOST: why"""
    seq: int = 0
    """STEP, SUB, ROUND and REPLY: the radio's request number (module doc)"""


def _pack_packets(packets: list[tuple[int, bytes]]) -> bytes:
    parts = [_COUNT.pack(len(packets))]
    for sender, data in packets:
        parts.append(_PKT.pack(sender, len(data)))
        parts.append(data)
    return b"".join(parts)


def _unpack_packets(buf: bytes, offset: int) -> tuple[tuple[int, bytes], ...]:
    try:
        (count,) = _COUNT.unpack_from(buf, offset)
        offset += _COUNT.size
        out = []
        for _ in range(count):
            sender, length = _PKT.unpack_from(buf, offset)
            offset += _PKT.size
            data = buf[offset:offset + length]
            if len(data) != length:
                raise WireError("truncated packet list")
            offset += length
            out.append((sender, bytes(data)))
    except struct.error as exc:
        raise WireError(f"truncated packet list ({exc})") from exc
    if offset != len(buf):
        raise WireError("trailing bytes after packet list")
    return tuple(out)


def step_msg(tick: int, now_s: float, seq: int = 0) -> bytes:
    """Lockstep: advance the vehicle to ``now_s``."""
    return STEP + _TICK.pack(seq, tick, now_s)


def sub_msg(tick: int, now_s: float, first: bool, seq: int = 0) -> bytes:
    """Lockstep with radio delay: advance the vehicle one substep to ``now_s``."""
    return SUB + _ROUND.pack(seq, tick, now_s, int(first))


def round_msg(tick: int, now_s: float, decide: bool, packets: list[tuple[int, bytes]],
              seq: int = 0) -> bytes:
    """Lockstep: the air packets heard this round (``decide``: consult the leader process)."""
    return ROUND + _ROUND.pack(seq, tick, now_s, int(decide)) + _pack_packets(packets)


def with_seq(request: bytes, seq: int) -> bytes:
    """A STEP, SUB or ROUND request (as built above) renumbered ``seq``."""
    return request[:1] + struct.pack("<I", seq) + request[5:]


def finish_msg() -> bytes:
    """Lockstep: end of the run."""
    return FINISH


def air_msg(node: int, packets: list[bytes]) -> bytes:
    """Realtime: air packets sent by (to the radio) or heard from (to a vehicle) ``node``."""
    return AIR + bytes([node]) + _pack_packets([(node, p) for p in packets])


def reply_msg(tick: int, node: int, state: np.ndarray, packets: list[bytes],
              seq: int = 0) -> bytes:
    """Lockstep: a vehicle's answer to request ``seq`` (STEP, SUB or ROUND) with what it
    transmits."""
    return (REPLY + _REPLY.pack(seq, tick, node, *(float(v) for v in state))
            + _pack_packets([(node, p) for p in packets]))


def truth_msg(node: int, now_s: float, state: np.ndarray) -> bytes:
    """Realtime: a vehicle's true state for the radio's range computation."""
    return TRUTH + _TRUTH.pack(node, now_s, *(float(v) for v in state))


def counters_msg(node: int, counters: Mapping[str, int | str]) -> bytes:
    """A vehicle's firmware counters (JSON numbers)."""
    return COUNTERS + bytes([node]) + json.dumps(counters, sort_keys=True).encode()


def hello_msg(node: int) -> bytes:
    """A vehicle is up and listening."""
    return HELLO + bytes([node])


def start_msg(epoch_s: float) -> bytes:
    """Realtime: simulation time 0 is ``time.monotonic() == epoch_s``."""
    return START + _EPOCH.pack(epoch_s)


def fix_msg() -> bytes:
    """Companion runs: every companion is on its autopilot's port (the GPS fix)."""
    return FIX


def go_msg(epoch_s: float) -> bytes:
    """Companion runs: the flight's simulation time 0 is ``time.monotonic() == epoch_s``."""
    return GO + _EPOCH.pack(epoch_s)


def lost_msg(reporter: int, subject: int, reason: str) -> bytes:
    """``reporter`` saw process ``subject`` die or hang, for ``reason`` (one line)."""
    return LOST + _LOST.pack(reporter, subject) + reason.encode()[:MAX_REASON_BYTES]


def summary_msg(text: str) -> bytes:
    """The radio's summary for the launcher, when no file could hold it."""
    return SUMMARY + text.encode()


def decode(buf: bytes) -> Message:
    """Decode one datagram; raises WireError when it is malformed."""
    if not buf:
        raise WireError("empty datagram")
    kind, body = buf[:1], buf[1:]
    try:
        if kind == STEP:
            seq, tick, now_s = _TICK.unpack(body)
            return Message(kind, tick, now_s, seq=seq)
        if kind == SUB:
            seq, tick, now_s, first = _ROUND.unpack(body)
            return Message(kind, tick, now_s, decide=bool(first), seq=seq)
        if kind == ROUND:
            seq, tick, now_s, decide = _ROUND.unpack_from(body)
            return Message(kind, tick, now_s, decide=bool(decide),
                           packets=_unpack_packets(body, _ROUND.size), seq=seq)
        if kind in (FINISH, FIX):
            return Message(kind)
        if kind == SUMMARY:
            return Message(kind, text=body.decode())
        if kind == HELLO:
            return Message(kind, node=body[0])
        if kind in (START, GO):
            (epoch_s,) = _EPOCH.unpack(body)
            return Message(kind, now_s=epoch_s)
        if kind == AIR:
            packets = _unpack_packets(body, 1)
            if not packets or any(sender != body[0] for sender, _ in packets):
                raise WireError("air message without packets, or with mixed senders")
            return Message(kind, node=body[0], packets=packets)
        if kind == REPLY:
            seq, tick, node, *state = _REPLY.unpack_from(body)
            return Message(kind, tick, node=node, state=tuple(state),
                           packets=_unpack_packets(body, _REPLY.size), seq=seq)
        if kind == TRUTH:
            node, now_s, *state = _TRUTH.unpack(body)
            return Message(kind, now_s=now_s, node=node, state=tuple(state))
        if kind == COUNTERS:
            counters = json.loads(body[1:].decode())
            if not isinstance(counters, dict) or not all(
                    isinstance(v, str) or (type(v) is int and v >= 0)
                    for v in counters.values()):
                raise WireError("counters must be a JSON object of counts >= 0 and names")
            return Message(kind, node=body[0], counters=counters)
        if kind == LOST:
            reporter, subject = _LOST.unpack_from(body)
            if subject > LEADER_PROCESS or len(body) > _LOST.size + MAX_REASON_BYTES:
                raise WireError("LOST names no process of the run, or its reason is too long")
            return Message(kind, node=reporter, subject=subject,
                           text=body[_LOST.size:].decode(errors="replace"))
    except (struct.error, UnicodeDecodeError, json.JSONDecodeError, IndexError,
            RecursionError) as exc:
        raise WireError(f"malformed {kind!r} datagram ({exc})") from exc
    raise WireError(f"unknown datagram kind {kind!r}")


@dataclass
class WireStats:
    """Internal datagrams a :class:`Channel` dropped, by kind."""

    foreign: int = 0
    """without the run's token, or from an address that is not the node it names"""
    malformed: int = 0
    socket_errors: int = 0
    """receive errors (e.g. ICMP port unreachable after a peer exited)"""
    before_connect: int = 0
    """datagrams queued between the bind and the connect to the peer, from anyone (dropped
    unread: the peer sends nothing before it hears from this socket)"""

    @property
    def total(self) -> int:
        """Every datagram dropped."""
        return sum(getattr(self, f.name) for f in fields(self))


class Channel:
    """One process's internal UDP socket on ``bind``; only the run's datagrams get through.

    ``peer``: connect to it (a vehicle to the radio), so nothing else is even delivered;
    what reached the port between its bind and the connect is dropped then (counted).
    """

    def __init__(self, token: bytes, bind: tuple[str, int], rcvbuf_bytes: int,
                 peer: tuple[str, int] | None = None) -> None:
        if len(token) != TOKEN_BYTES:
            raise ValueError(f"the run token is {TOKEN_BYTES} bytes, got {len(token)}")
        self._token = token
        self.stats = WireStats()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
            self.sock.bind(bind)
            if peer is not None:
                self.sock.connect(peer)
                self.stats.before_connect = discard_queued(self.sock)
        except OSError:
            self.sock.close()
            raise

    def fileno(self) -> int:
        """The socket's descriptor, for selectors."""
        return self.sock.fileno()

    def send(self, payload: bytes, addr: tuple[str, int] | None = None) -> None:
        """Send one datagram to ``addr`` (or the connected peer)."""
        if addr is None:
            self.sock.send(self._token + payload)
        else:
            self.sock.sendto(self._token + payload, addr)

    def receive(self) -> tuple[Message, tuple[str, int]] | None:
        """One datagram, checked and decoded with its sender; None (counted) if dropped."""
        try:
            data, addr = self.sock.recvfrom(TOKEN_BYTES + MAX_DATAGRAM)
        except ConnectionRefusedError:
            self.stats.socket_errors += 1
            return None
        return self._check(data, addr)

    def drain(self, limit: int = DRAIN_LIMIT) -> list[tuple[Message, tuple[str, int]]]:
        """Every datagram waiting now (at most ``limit``), without blocking: the run's,
        decoded with their senders; the rest counted and dropped at O(1) each, so that a
        flood of junk costs a receive and a compare per datagram and no wake-up."""
        out = []
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(TOKEN_BYTES + MAX_DATAGRAM, socket.MSG_DONTWAIT)
            except BlockingIOError:
                break
            except ConnectionRefusedError:
                self.stats.socket_errors += 1
                continue
            got = self._check(data, addr)
            if got is not None:
                out.append(got)
        return out

    def _check(self, data: bytes, addr: tuple[str, int]) -> tuple[Message, tuple[str, int]] | None:
        if not hmac.compare_digest(data[:TOKEN_BYTES], self._token):
            self.stats.foreign += 1
            return None
        try:
            msg = decode(data[TOKEN_BYTES:])
        except WireError:
            self.stats.malformed += 1
            return None
        return msg, (str(addr[0]), int(addr[1]))

    def close(self) -> None:
        """Close the socket."""
        self.sock.close()
