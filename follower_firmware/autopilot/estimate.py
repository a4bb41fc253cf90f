"""The vehicle's state as a companion computer knows it: from its autopilot's telemetry.

``ATTITUDE`` (roll, yaw, roll rate), ``LOCAL_POSITION_NED`` (x north, y east) and
``VFR_HUD`` (airspeed) give the planar state ``(x_m east, y_m north, psi_rad
counter-clockwise from east, phi_rad, speed_mps, w_radps)``::

    x_m = LOCAL_POSITION_NED.y    y_m = LOCAL_POSITION_NED.x
    psi = wrap(pi/2 - ATTITUDE.yaw)   phi = ATTITUDE.roll   w = ATTITUDE.rollspeed
    speed = VFR_HUD.airspeed

All float32 on the wire. The body roll rate equals the model's roll rate at zero pitch.
"""

from __future__ import annotations

import math

import numpy as np

from follower_firmware.link import mavlink
from follower_firmware.swarm import wrap_angle


class TelemetryEstimate:
    """The latest state the autopilot reported; ``complete`` once every part arrived."""

    def __init__(self, state: np.ndarray) -> None:
        self.state = np.array(state, dtype=float)
        self._seen: set[str] = set()

    @property
    def complete(self) -> bool:
        """Whether attitude, position and airspeed have all been heard."""
        return self._seen >= {"ATTITUDE", "LOCAL_POSITION_NED", "VFR_HUD"}

    def update(self, msg: mavlink.MAVLink_message) -> None:
        """Fold one autopilot message in (others are ignored); non-finite values are not."""
        kind = msg.get_type()
        s = self.state.copy()
        if kind == "ATTITUDE":
            s[2] = wrap_angle(math.pi / 2 - float(msg.yaw))
            s[3], s[5] = float(msg.roll), float(msg.rollspeed)
        elif kind == "LOCAL_POSITION_NED":
            s[0], s[1] = float(msg.y), float(msg.x)
        elif kind == "VFR_HUD":
            s[4] = float(msg.airspeed)
        else:
            return
        if np.all(np.isfinite(s)):
            self.state = s
            self._seen.add(kind)
