"""MAVLink frame geometry, and whole frames out of a byte stream (serial, TCP).

:func:`frame_length` reads a frame's length from its first bytes (MAVLink 1 or 2, signed or
not), without decoding it.

:meth:`follower_firmware.link.MavCodec.parse` takes one datagram and counts bytes left at its
end as a truncated frame. A stream has no datagrams: a frame may arrive in pieces over
several reads. :class:`FramedLink` keeps the bytes of a frame that has not fully arrived and
hands on everything before it, so each :meth:`FramedLink.recv` returns whole frames (and
whatever garbage came between them, for the codec to count).

:class:`FrameStream` cuts a stream into its frames alone, each optionally behind a fixed-size
envelope that starts with known bytes (the companions' air packets on a serial radio): bytes
that start none are dropped, each run counted once.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

from follower_firmware.transport import MAX_DATAGRAM_BYTES, MAX_FRAME_BYTES, Link

MAGIC_V2 = 0xFD
MAGIC_V1 = 0xFE
IFLAG_SIGNED = 0x01
"""MAVLink 2's incompat flag of a signed frame (pymavlink's MAVLINK_IFLAG_SIGNED)"""
SIGNATURE_LEN = 13
_V2_MIN = 12  # header 10 + CRC 2
_V1_MIN = 8  # header 6 + CRC 2


def frame_length(data: bytes | bytearray, start: int = 0) -> int | None:
    """Total length of the frame whose magic byte is at ``start``; None if no header fits."""
    avail = len(data) - start
    magic = data[start]
    if magic == MAGIC_V2 and avail >= 3:
        sig = SIGNATURE_LEN if data[start + 2] & IFLAG_SIGNED else 0
        return _V2_MIN + data[start + 1] + sig
    if magic == MAGIC_V1 and avail >= 2:
        return _V1_MIN + data[start + 1]
    return None


def leading_frames(data: bytes | bytearray) -> Iterator[tuple[int, int]]:
    """(start, length) of each whole frame of ``data`` in turn from its first byte, up to the
    first byte that starts no whole frame (garbage or a torn frame): a datagram's frames."""
    i, n = 0, len(data)
    while i < n:
        total = frame_length(data, i) if data[i] in (MAGIC_V1, MAGIC_V2) else None
        if total is None or i + total > n:
            return
        yield i, total
        i += total


def split_stream(data: bytes) -> tuple[bytes, bytes]:
    """(whole part, tail): the tail is an incomplete frame at the end of ``data`` (at most
    one frame long), the whole part everything before it."""
    i, n = 0, len(data)
    while i < n:
        if data[i] in (MAGIC_V1, MAGIC_V2):
            total = frame_length(data, i)
            if total is None or i + total > n:
                if n - i < MAX_FRAME_BYTES:
                    return data[:i], data[i:]
                i += 1  # a false magic byte cannot hold back more than one frame's length
                continue
            i += total
        else:
            i += 1
    return data, b""


class FramedLink(Link):
    """A stream link whose :meth:`recv` returns only whole frames (see the module doc)."""

    def __init__(self, inner: Link) -> None:
        self.url = inner.url
        self._inner = inner
        self._tail = b""

    @property
    def oversize(self) -> int:  # type: ignore[override]
        """What the inner link dropped for size."""
        return self._inner.oversize

    def fileno(self) -> int:
        """The inner link's descriptor, for selectors."""
        fd: int = self._inner.fileno()  # type: ignore[attr-defined]
        return fd

    def send(self, data: bytes) -> None:
        """Write ``data`` to the stream."""
        self._inner.send(data)

    def recv(self, timeout_s: float) -> bytes:
        """The next run of whole frames; LinkTimeout when none completes in time."""
        deadline = time.monotonic() + timeout_s
        whole = b""
        while not whole:
            data = self._inner.recv(max(0.0, deadline - time.monotonic()))
            whole, self._tail = split_stream(self._tail + data)
        return whole

    def close(self) -> None:
        """Close the inner link."""
        self._inner.close()


class FrameStream:
    """Whole units out of stream reads: a frame, behind ``envelope`` bytes starting with
    ``head`` when those are given (see the module doc)."""

    def __init__(self, head: bytes = b"", envelope: int = 0) -> None:
        if len(head) > envelope:
            raise ValueError(f"the head ({len(head)} bytes) must fit in the envelope "
                             f"({envelope} bytes)")
        self._head = head
        self._envelope = envelope
        self._buf = bytearray()
        self.skipped = 0
        """runs of bytes dropped for starting no unit (or an over-long backlog)"""

    def _may_start(self, at: int) -> bool:
        """Whether a unit may start at ``at``: its head and its frame's magic byte match
        where the bytes have arrived (a partial unit at the end may still become one)."""
        buf, head, env = self._buf, self._head, self._envelope
        got = buf[at:at + len(head)]
        if got != head[:len(got)]:
            return False
        return at + env >= len(buf) or buf[at + env] in (MAGIC_V1, MAGIC_V2)

    def feed(self, data: bytes) -> list[bytes]:
        """Append ``data``; every unit now complete, in order."""
        buf, env = self._buf, self._envelope
        buf += data
        out: list[bytes] = []
        while buf:
            if not self._may_start(0):
                cut = next((i for i in range(1, len(buf)) if self._may_start(i)), len(buf))
                del buf[:cut]
                self.skipped += 1
                continue
            total = frame_length(buf, env) if len(buf) > env else None
            if total is None or env + total > len(buf):
                break
            out.append(bytes(buf[:env + total]))
            del buf[:env + total]
        if len(buf) > env + MAX_DATAGRAM_BYTES:  # a tail this long can never finish one unit
            buf.clear()
            self.skipped += 1
        return out
