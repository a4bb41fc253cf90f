"""The per-vehicle tlogs of a companion run, kept by the ground-station router.

In most runs each SITL vehicle process logs what its firmware sends the ground station to
``vehicleN.tlog`` (``swarm_sitl.processes.vehicle``). A companion run
(:attr:`RunConfig.companions`) has no vehicle processes: the firmware is the ``swarm
follower`` processes, and every frame they send the ground station passes through the
router. So there the router keeps the logs: what vehicle sysid N sent it goes to
``vehicleN.tlog`` in the run's log directory, whole frames only, as it came, and the
launcher merges the six into ``run.tlog`` as in every run.

The records are stamped on the wall clock, Unix time as the router reads it when the frame
arrives: a companion flies on the wall clock and has no simulation time to stamp with
(the vehicle processes' logs are stamped the run's start plus simulation time).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from pathlib import Path

from follower_firmware.framing import leading_frames
from follower_firmware.link import TlogWriter

FLUSH_S = 1.0
"""wall seconds between flushes (a SIGKILL of the router loses at most this much)"""


class VehicleTlogs:
    """``vehicle1.tlog`` ... ``vehicle{count}.tlog`` in ``log_dir``, stamped by ``clock``.

    A log that cannot be written (a full disk) keeps what was flushed; the router routes on,
    and says so once, in one line on stderr.
    """

    def __init__(self, log_dir: str | Path, count: int,
                 clock: Callable[[], float] = time.time) -> None:
        self.writers = [TlogWriter(Path(log_dir) / f"vehicle{n + 1}.tlog")
                        for n in range(count)]
        self.clock = clock
        self.failed = False
        self._next_flush = time.monotonic() + FLUSH_S

    def record(self, node: int, data: bytes) -> None:
        """Log the frames of one datagram vehicle ``node`` (index, sysid - 1) sent."""
        now_s = self.clock()
        # whole frames only: what follows a byte that starts no frame is not logged
        for i, total in leading_frames(data):
            self.writers[node].write(data[i:i + total], now_s)

    def tick(self) -> None:
        """Flush when :data:`FLUSH_S` has passed since the last flush."""
        if time.monotonic() >= self._next_flush:
            self._next_flush = time.monotonic() + FLUSH_S
            for writer in self.writers:
                writer.flush()
            self._report()

    def close(self) -> None:
        """Flush and close every log."""
        for writer in self.writers:
            writer.close()
        self._report()

    def _report(self) -> None:
        if self.failed:
            return
        for writer in self.writers:
            if writer.error is not None:
                self.failed = True
                print(f"gcs router: tlog {writer.path} kept up to here, no more written: "
                      f"{writer.error.strerror or writer.error}", file=sys.stderr, flush=True)
                return
