"""MAVLink over a byte stream (a serial port): cut the bytes into whole frames.

A datagram link hands :meth:`~follower_firmware.link.MavCodec.parse` one datagram at a time;
a serial port delivers bytes in arbitrary pieces, so a frame may arrive in two reads.
:class:`FrameStream` keeps the unfinished tail and hands out complete frames only; bytes that
start no frame are skipped (each run counted once in :attr:`FrameStream.skipped`).
"""

from __future__ import annotations

from follower_firmware.link import MAX_DATAGRAM_BYTES, frame_length

_MAGICS = (0xFD, 0xFE)


class FrameStream:
    """Reassembles MAVLink frames from stream reads."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.skipped = 0
        """runs of bytes dropped for starting no frame (or an over-long backlog)"""

    def feed(self, data: bytes) -> list[bytes]:
        """Append ``data``; every frame now complete, in order."""
        buf = self._buf
        buf += data
        out: list[bytes] = []
        while buf:
            if buf[0] not in _MAGICS:
                cut = next((i for i, b in enumerate(buf) if b in _MAGICS), len(buf))
                del buf[:cut]
                self.skipped += 1
                continue
            total = frame_length(buf)
            if total is None or total > len(buf):
                break
            out.append(bytes(buf[:total]))
            del buf[:total]
        if len(buf) > MAX_DATAGRAM_BYTES:  # a tail this long can never finish one frame
            buf.clear()
            self.skipped += 1
        return out
