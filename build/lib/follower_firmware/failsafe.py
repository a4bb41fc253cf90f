"""Flight modes and the setpoint-loss failsafe timeline, on simulation time.

=================  ===========  ==============================================================
mode               custom_mode  entered
=================  ===========  ==============================================================
OFFBOARD           1            at boot, and on every fresh valid setpoint (rejoin)
FAILSAFE_LEVEL     2            no valid setpoint for ``fs_short_s`` (1.5 s): wings level,
                                cruise speed
FAILSAFE_LOITER    3            no valid setpoint for ``fs_long_s`` (5 s): constant bank
                                ``loiter_bank_rad`` (a circle around where it is)
=================  ===========  ==============================================================

The silence clock starts at the first :meth:`Failsafe.update` (boot) when no setpoint has
arrived yet. Every change of mode is reported by :meth:`Failsafe.update` so the node can send
``STATUSTEXT``; entering either failsafe mode counts as one failsafe event.
"""

from __future__ import annotations

from enum import IntEnum

from follower_firmware.params import FirmwareParams


class Mode(IntEnum):
    """Flight mode, sent as HEARTBEAT.custom_mode."""

    OFFBOARD = 1
    FAILSAFE_LEVEL = 2
    FAILSAFE_LOITER = 3


class Failsafe:
    """The mode state machine: fed valid setpoints and the clock, it reports mode changes."""

    def __init__(self) -> None:
        self.mode = Mode.OFFBOARD
        self.last_valid_s: float | None = None
        """simulation time of the last valid setpoint (or of boot, before the first one)"""
        self.events = 0

    def on_setpoint(self, now_s: float) -> Mode | None:
        """A valid setpoint arrived; returns the new mode if this was a rejoin."""
        self.last_valid_s = now_s
        if self.mode != Mode.OFFBOARD:
            self.mode = Mode.OFFBOARD
            return self.mode
        return None

    def update(self, now_s: float, params: FirmwareParams) -> Mode | None:
        """Advance to ``now_s``; returns the new mode if it changed."""
        if self.last_valid_s is None:
            self.last_valid_s = now_s
        silent_s = now_s - self.last_valid_s
        if silent_s >= params.fs_long_s:
            wanted = Mode.FAILSAFE_LOITER
        elif silent_s >= params.fs_short_s:
            wanted = Mode.FAILSAFE_LEVEL
        else:
            wanted = self.mode
        if wanted == self.mode:
            return None
        if self.mode == Mode.OFFBOARD:
            self.events += 1
        self.mode = wanted
        return wanted
