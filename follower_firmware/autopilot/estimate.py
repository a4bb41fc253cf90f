"""The vehicle's state as a companion computer knows it: from its autopilot's telemetry.

``ATTITUDE`` (roll, yaw, roll rate), ``LOCAL_POSITION_NED`` (x north, y east) and
``VFR_HUD`` (airspeed) give the planar state ``(x_m east, y_m north, psi_rad
counter-clockwise from east, phi_rad, speed_mps, w_radps)``::

    x_m = LOCAL_POSITION_NED.y    y_m = LOCAL_POSITION_NED.x
    psi = wrap(pi/2 - ATTITUDE.yaw)   phi = ATTITUDE.roll   w = ATTITUDE.rollspeed
    speed = VFR_HUD.airspeed

All float32 on the wire. The body roll rate equals the model's roll rate at zero pitch.

``LOCAL_POSITION_NED`` is relative to the autopilot's own EKF origin, which on an aircraft
is wherever it got its first GPS fix: every aircraft's is a different point. So with the
swarm's shared home position (:class:`~follower_firmware.params.Home`, the same on every
companion and the leader) the position comes from ``GLOBAL_POSITION_INT`` instead and
``LOCAL_POSITION_NED`` is not used for it::

    (x_m, y_m) = home.to_local(lat / 1e7, lon / 1e7)     (flat earth round the home)
    alt_msl = alt / 1000    climb = -vz / 100    v_north, v_east = vx / 100, vy / 100

(the heading stays ``ATTITUDE.yaw``, from true north on both autopilots). Without a home
(the SITL, whose personalities put their local origin at the home) ``LOCAL_POSITION_NED``
places the vehicle.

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
from follower_firmware.params import Home
from follower_firmware.swarm import wrap_angle
from follower_firmware.telemetry import AirData

_AIR_FIELDS = AirData._fields


class TelemetryEstimate:
    """The latest state the autopilot reported; ``complete`` once every part arrived."""

    def __init__(self, state: np.ndarray, home: Home | None = None) -> None:
        self.state = np.array(state, dtype=float)
        self.home = home
        """the swarm's shared home: position from GLOBAL_POSITION_INT (module doc)"""
        self._position = "LOCAL_POSITION_NED" if home is None else "GLOBAL_POSITION_INT"
        self._seen: set[str] = set()
        self._air: dict[str, float] = {}

    @property
    def complete(self) -> bool:
        """Whether attitude, position and airspeed have all been heard."""
        return self._seen >= {"ATTITUDE", self._position, "VFR_HUD"}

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
        elif kind == "LOCAL_POSITION_NED" and self.home is None:
            s[0], s[1] = float(msg.y), float(msg.x)
            air = {"v_north_mps": msg.vx, "v_east_mps": msg.vy}
        elif kind == "GLOBAL_POSITION_INT" and self.home is not None:
            s[0], s[1] = self.home.to_local(msg.lat / 1e7, msg.lon / 1e7)
            air = {"v_north_mps": msg.vx / 100, "v_east_mps": msg.vy / 100,
                   "alt_msl_m": msg.alt / 1000, "climb_mps": -msg.vz / 100}
        elif kind == "VFR_HUD":
            s[4] = float(msg.airspeed)
            air = {"groundspeed_mps": msg.groundspeed, "throttle": msg.throttle / 100}
            if self.home is None:  # else GLOBAL_POSITION_INT's integer height is the one
                air |= {"alt_msl_m": msg.alt, "climb_mps": msg.climb}
        else:
            return
        air = {k: float(v) for k, v in air.items()}
        if np.all(np.isfinite(s)) and all(math.isfinite(v) for v in air.values()):
            self.state = s
            self._air.update(air)
            self._seen.add(kind)
