"""MAVLink frame geometry, and whole frames out of a byte stream (serial, TCP).

:func:`frame_length` reads a frame's length from its first bytes (MAVLink 1 or 2, signed or
not), without decoding it.

:meth:`follower_firmware.link.MavCodec.parse` takes one datagram and counts bytes left at its
end as a truncated frame. A stream has no datagrams: a frame may arrive in pieces over
several reads. :class:`FramedLink` keeps the bytes of a frame that has not fully arrived and
hands on everything before it, so each :meth:`FramedLink.recv` returns whole frames (and
whatever garbage came between them, for the codec to count).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

from follower_firmware.transport import MAX_FRAME_BYTES, Link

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
