"""Telemetry logs (``.tlog``, pymavlink's format, readable by ``mavlogdump.py`` and MAVExplorer).

Each record is an 8-byte big-endian unsigned timestamp in microseconds since the Unix epoch
followed by one raw MAVLink frame. :class:`TlogWriter` stamps ``epoch_s`` (the SITL passes
the run's start time) plus the caller's time (simulation seconds), never earlier than the
record before it: a log is in the order it was sent, as a reader counting sequence numbers
(``mavloss.py``, MAVProxy) needs it, even when a host's clock reads differ by a hair.
:class:`TlogLink` replays a log as a read-only link.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from types import TracebackType

from follower_firmware.framing import frame_length
from follower_firmware.transport import Link, LinkError

_TLOG_STAMP = struct.Struct(">Q")


class TlogLink(Link):
    """Read-only replay of a ``.tlog``: :meth:`recv` returns one frame per call."""

    def __init__(self, path: str | Path) -> None:
        self.url = str(path)
        self._file = open(path, "rb")  # noqa: SIM115 - closed by close()
        self.last_time_s = 0.0
        """timestamp of the last record returned, in the log's seconds"""

    def send(self, data: bytes) -> None:
        """Always fails: a log cannot be written through a replay link."""
        raise LinkError(f"{self.url}: a .tlog replay link is read-only")

    def recv_record(self) -> tuple[float, bytes]:
        """(timestamp_s, frame) of the next record; EOFError at the end of the log."""
        stamp = self._file.read(_TLOG_STAMP.size)
        if not stamp:
            raise EOFError(f"{self.url}: end of log")
        head = self._file.read(3)
        if len(stamp) < _TLOG_STAMP.size or len(head) < 2:
            raise LinkError(f"{self.url}: truncated record at the end of the log")
        total = frame_length(head)
        if total is None:
            raise LinkError(f"{self.url}: corrupt record near byte {self._file.tell() - 3}")
        rest = self._file.read(total - len(head))
        if len(rest) < total - len(head):
            raise LinkError(f"{self.url}: truncated record at the end of the log")
        self.last_time_s = _TLOG_STAMP.unpack(stamp)[0] / 1e6
        return self.last_time_s, head + rest

    def recv(self, timeout_s: float) -> bytes:
        """The next frame (replay never waits; ``timeout_s`` is accepted for the interface)."""
        return self.recv_record()[1]

    def close(self) -> None:
        """Close the file."""
        self._file.close()


class TlogWriter:
    """Append (timestamp, frame) records to a ``.tlog``; context manager.

    Records are stamped ``epoch_s + time_s`` (Unix seconds), never before the previous one.
    A write that fails (a full disk) keeps the file as flushed so far, records the error in
    :attr:`error` and drops every later record (counted in :attr:`dropped`): a vehicle flies
    on when its log cannot.
    """

    def __init__(self, path: str | Path, epoch_s: float = 0.0) -> None:
        if not (math.isfinite(epoch_s) and epoch_s >= 0):
            raise ValueError(f"tlog epoch must be a Unix time >= 0 s, got {epoch_s}")
        self.path = Path(path)
        self.epoch_s = epoch_s
        self._last_us = 0
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        self.error: OSError | None = None
        """the first failed write (then nothing more is written)"""
        self.dropped = 0
        """records not written after :attr:`error`"""

    def write(self, frame: bytes, time_s: float) -> None:
        """Record one MAVLink frame at ``time_s`` seconds (>= 0) after the epoch."""
        if not time_s >= 0:
            raise ValueError(f"tlog timestamps must be >= 0 s, got {time_s}")
        if self.error is not None:
            self.dropped += 1
            return
        self._last_us = max(self._last_us, round((self.epoch_s + time_s) * 1e6))
        try:
            self._file.write(_TLOG_STAMP.pack(self._last_us) + frame)
        except OSError as exc:
            self.error = exc
            self.dropped += 1

    def flush(self) -> None:
        """Push buffered records to the file."""
        if self.error is None:
            try:
                self._file.flush()
            except OSError as exc:
                self.error = exc

    def close(self) -> None:
        """Flush and close."""
        try:
            self._file.close()
        except OSError as exc:  # the last flush: what was flushed before stays
            self.error = self.error or exc

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

