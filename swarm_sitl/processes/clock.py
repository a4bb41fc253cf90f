"""Simulation clocks. Every timeout in the stack runs on simulation time from one of these.

* lockstep: simulation time is ``tick * dt_s``, and the tick advances only when the radio
  (the coordinator, ``swarm_sitl.processes.radio``) has heard every process finish the current one;
  nothing here sleeps. The same seed gives the same flight at any machine speed.
* realtime: simulation time runs ``speedup`` times faster than ``time.monotonic()`` from a
  shared epoch (``CLOCK_MONOTONIC`` is system-wide on Linux, so all processes on the host
  agree on it).
"""

from __future__ import annotations

import math
import time


class RealtimeClock:
    """Simulation seconds from a monotonic epoch, scaled by a speed-up factor."""

    def __init__(self, epoch_s: float, speedup: float) -> None:
        if not (math.isfinite(speedup) and speedup > 0):
            raise ValueError(f"speedup must be a positive number, got {speedup}")
        self.epoch_s = epoch_s
        self.speedup = speedup

    def now_s(self) -> float:
        """Current simulation time (negative before the epoch)."""
        return (time.monotonic() - self.epoch_s) * self.speedup

    def wall_until(self, sim_s: float) -> float:
        """Wall seconds until simulation time ``sim_s`` (0 when it has passed)."""
        return max(0.0, self.epoch_s + sim_s / self.speedup - time.monotonic())

