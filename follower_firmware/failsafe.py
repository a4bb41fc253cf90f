"""Flight modes and the setpoint-loss failsafe timeline, on simulation time.

The firmware announces itself as ArduPilot (``MAV_AUTOPILOT_ARDUPILOTMEGA``, fixed wing), so
its modes are ArduPlane's, by number and by behaviour: a ground station (MAVProxy through
pymavlink's ArduPlane table, QGroundControl through its ArduPlane plugin) names them right.

======  ===========  ===================================================================
mode    custom_mode  entered, and what ArduPlane's mode of that number does that this does
======  ===========  ===================================================================
GUIDED  15           at boot, and on every fresh valid setpoint (rejoin): flies the
                     leader's SET_ATTITUDE_TARGET, as ArduPlane's GUIDED flies an external
                     attitude target; before the first one, wings level at the speed held
FBWB    6            no valid setpoint for ``fs_short_s`` (1.5 s): wings level, cruise
                     airspeed, altitude held (ArduPlane's FBWB with centred sticks; its
                     short failsafe goes there with ``FS_SHORT_ACTN`` = 4)
CIRCLE  1            no valid setpoint for ``fs_long_s`` (5 s): constant bank
                     ``loiter_bank_rad``, a circle around where it is, no waypoint
                     (ArduPlane's CIRCLE, not its LOITER, which circles a GPS point)
======  ===========  ===================================================================

The silence clock starts at the first valid setpoint, not at boot: a follower that has never
heard its leader stays in GUIDED, wings level at the speed it was handed over at (the inner
loop's rule before any setpoint), and enters no failsafe. That is the rule of both
autopilots for a link that never existed: ArduPlane's ``Plane::check_long_failsafe``
(``ArduPlane/system.cpp``) takes the GCS failsafe only while ``failsafe.last_heartbeat_ms``
(in recent releases the ground station's last-seen time) is non-zero, i.e. after a first
contact, and PX4's offboard-loss fallback
(``src/modules/commander/failsafe/failsafe.cpp``, ``checkModeFallback``) acts only in a mode
that needs the offboard signal, which a vehicle never streamed to never enters. It is also
what the env flies for a follower no setpoint has reached (``level_command``). A follower
that lost a leader it had keeps the timeline above.

Every change of mode is reported by :meth:`Failsafe.update` so the node can send
``STATUSTEXT``; entering either failsafe mode counts as one failsafe event.
"""

from __future__ import annotations

from enum import IntEnum

from follower_firmware.params import FirmwareParams


class Mode(IntEnum):
    """Flight mode, sent as HEARTBEAT.custom_mode."""

    GUIDED = 15
    FBWB = 6
    CIRCLE = 1


class Failsafe:
    """The mode state machine: fed valid setpoints and the clock, it reports mode changes."""

    def __init__(self) -> None:
        self.mode = Mode.GUIDED
        self.last_valid_s: float | None = None
        """simulation time of the last valid setpoint; None before the first one"""
        self.events = 0

    def on_setpoint(self, now_s: float) -> Mode | None:
        """A valid setpoint arrived; returns the new mode if this was a rejoin."""
        self.last_valid_s = now_s
        if self.mode != Mode.GUIDED:
            self.mode = Mode.GUIDED
            return self.mode
        return None

    def update(self, now_s: float, params: FirmwareParams) -> Mode | None:
        """Advance to ``now_s``; returns the new mode if it changed."""
        if self.last_valid_s is None:
            return None  # never heard: no link to lose yet (module doc)
        silent_s = now_s - self.last_valid_s
        if silent_s >= params.fs_long_s:
            wanted = Mode.CIRCLE
        elif silent_s >= params.fs_short_s:
            wanted = Mode.FBWB
        else:
            wanted = self.mode
        if wanted == self.mode:
            return None
        if self.mode == Mode.GUIDED:
            self.events += 1
        self.mode = wanted
        return wanted
