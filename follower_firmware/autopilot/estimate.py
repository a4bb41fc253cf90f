"""The vehicle's state as a companion computer knows it: from its autopilot's telemetry.

``ATTITUDE`` (roll, yaw, roll rate), ``LOCAL_POSITION_NED`` (x north, y east) and
``VFR_HUD`` (airspeed) give the planar state ``(x_m east, y_m north, psi_rad
counter-clockwise from east, phi_rad, speed_mps, w_radps)``::

    x_m = LOCAL_POSITION_NED.y    y_m = LOCAL_POSITION_NED.x
    psi = wrap(pi/2 - ATTITUDE.yaw)   phi = ATTITUDE.roll   w = ATTITUDE.rollspeed
    speed = VFR_HUD.airspeed

All float32 on the wire. The body roll rate equals the model's roll rate at zero pitch.

The same messages carry what the planar state leaves out, kept as
:class:`~follower_firmware.telemetry.AirData` for the companion's own telemetry to the ground
station (so it forwards the height, climb, pitch and throttle the autopilot reports, not a
constant) and for adapters that close a height loop::

    alt_msl = VFR_HUD.alt   climb = VFR_HUD.climb   groundspeed = VFR_HUD.groundspeed
    throttle = VFR_HUD.throttle / 100
    pitch, pitchspeed, yawspeed = ATTITUDE.pitch, .pitchspeed, .yawspeed
    v_north, v_east = LOCAL_POSITION_NED.vx, .vy
"""

from __future__ import annotations

import math

import numpy as np

from follower_firmware.link import mavlink
from follower_firmware.swarm import wrap_angle
from follower_firmware.telemetry import AirData

_AIR_FIELDS = AirData._fields


class TelemetryEstimate:
    """The latest state the autopilot reported; ``complete`` once every part arrived."""

    def __init__(self, state: np.ndarray) -> None:
        self.state = np.array(state, dtype=float)
        self._seen: set[str] = set()
        self._air: dict[str, float] = {}

    @property
    def complete(self) -> bool:
        """Whether attitude, position and airspeed have all been heard."""
        return self._seen >= {"ATTITUDE", "LOCAL_POSITION_NED", "VFR_HUD"}

    @property
    def air_data(self) -> AirData | None:
        """Height, pitch, climb... as the autopilot last reported them; None until heard."""
        if not self.complete:
            return None
        return AirData(**{name: self._air[name] for name in _AIR_FIELDS})

    def update(self, msg: mavlink.MAVLink_message) -> None:
        """Fold one autopilot message in (others are ignored); non-finite values are not."""
        kind = msg.get_type()
        s = self.state.copy()
        air: dict[str, float]
        if kind == "ATTITUDE":
            s[2] = wrap_angle(math.pi / 2 - float(msg.yaw))
            s[3], s[5] = float(msg.roll), float(msg.rollspeed)
            air = {"pitch_rad": msg.pitch, "pitchspeed_radps": msg.pitchspeed,
                   "yawspeed_radps": msg.yawspeed}
        elif kind == "LOCAL_POSITION_NED":
            s[0], s[1] = float(msg.y), float(msg.x)
            air = {"v_north_mps": msg.vx, "v_east_mps": msg.vy}
        elif kind == "VFR_HUD":
            s[4] = float(msg.airspeed)
            air = {"alt_msl_m": msg.alt, "climb_mps": msg.climb,
                   "groundspeed_mps": msg.groundspeed, "throttle": msg.throttle / 100}
        else:
            return
        air = {k: float(v) for k, v in air.items()}
        if np.all(np.isfinite(s)) and all(math.isfinite(v) for v in air.values()):
            self.state = s
            self._air.update(air)
            self._seen.add(kind)
