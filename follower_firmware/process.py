"""The entry point of one of the stack's OS processes (the leader process, a SITL vehicle).

:func:`process_main` parses ``--config FILE`` (and, for a process that is one UAV,
``--node I``), builds the process from them, and runs it: SIGTERM (the launcher stopping
it) exits with ``stopped_code`` through the process's ``close``, everything built before the
run is frozen out of the cyclic garbage collector, and an expected failure is one line on
stderr (the process's :attr:`~Process.label`, then the error) and exit code 1, and a port
taken before the process could bind it is :data:`PORT_TAKEN_EXIT`. ``close`` runs however
the run ends.
"""

from __future__ import annotations

import argparse
import errno
import gc
import signal
import sys
from collections.abc import Callable, Iterable
from types import FrameType
from typing import Protocol, TextIO, TypeVar

from follower_firmware.swarm import NUM_UAVS

PORT_TAKEN_EXIT = 75
"""the exit code when a port chosen for the process was taken before it could bind
(EX_TEMPFAIL): its launcher starts the run again on fresh ports"""


class Process(Protocol):
    """What :func:`process_main` runs."""

    @property
    def label(self) -> str:
        """Who speaks in an error line (``leader``, ``vehicle 3``)."""

    def run(self) -> None:
        """Do the process's work, to its end."""

    def close(self) -> None:
        """Write what the process leaves behind and release its links."""


P = TypeVar("P", bound=Process)


class GuardedStream:
    """A process's stderr that survives its file failing (a full disk): the first failed
    write is remembered and everything after it is dropped and counted, instead of every
    error line becoming a traceback of its own."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.error: OSError | None = None
        self.dropped = 0

    def write(self, text: str) -> int:
        """Write ``text`` unless the stream already failed; its length either way."""
        if self.error is None:
            try:
                self.stream.write(text)
                self.stream.flush()
            except OSError as exc:
                self.error = exc
        if self.error is not None:
            self.dropped += 1
        return len(text)

    def flush(self) -> None:
        """Everything is flushed on write."""

    def fileno(self) -> int:
        """The underlying descriptor."""
        return self.stream.fileno()


def guard_stderr() -> None:
    """Make ``sys.stderr`` a :class:`GuardedStream` (once)."""
    if not isinstance(sys.stderr, GuardedStream):
        sys.stderr = GuardedStream(sys.stderr)


def process_main(description: str, argv: Iterable[str] | None,
                 build: Callable[[argparse.Namespace], P], *,
                 errors: tuple[type[Exception], ...], node: bool = False,
                 stopped_code: int = 0) -> int:
    """Parse the arguments, build the process, run it and close it; the exit code.

    ``build`` gets ``args.config`` (a path) and, with ``node``, ``args.node`` (a node
    index); ``errors`` are the failures reported as one line and exit code 1.
    """
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--config", required=True)
    if node:
        parser.add_argument("--node", type=int, required=True, choices=range(NUM_UAVS))
    args = parser.parse_args(list(argv) if argv is not None else None)

    def stop(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(stopped_code)  # unwind through close()

    signal.signal(signal.SIGTERM, stop)
    guard_stderr()
    try:
        proc = build(args)
    except OSError as exc:
        if exc.errno != errno.EADDRINUSE:
            raise
        print(f"a port chosen for this process was taken before it could bind: {exc}",
              file=sys.stderr)
        return PORT_TAKEN_EXIT
    # Everything built so far (pymavlink's tables, numpy) lives for the whole run: keep it
    # out of the cyclic collector's scans, which otherwise stall the realtime loop.
    gc.freeze()
    try:
        proc.run()
    except errors as exc:
        print(f"{proc.label}: {exc}", file=sys.stderr)
        return 1
    finally:
        proc.close()
    return 0
