"""Autopilot personalities: the simulated vehicle behind an autopilot that behaves as the
documented one (modes, hold times, limits, its own attitude loop).

A personality lives in the SITL airframe process (``swarm_sitl.processes.airframe``), between the
vehicle backend and the serial port to the companion computer: it takes the companion's
MAVLink, answers it as the real autopilot would, and each loop step turns its own targets into
the backend's command ``(a_v_mps2, alpha_phi_radps2)``.
"""

from __future__ import annotations

from swarm_sitl.autopilots.base import AirframeLimits, Personality
from swarm_sitl.model.config import Scenario

PERSONALITIES = ("arduplane", "px4")


def make_personality(name: str, sysid: int, sc: Scenario, state_xy: tuple[float, float],
                     tc_scale: float = 1.0) -> Personality:
    """The personality called ``name`` for UAV ``sysid`` starting at ``state_xy`` (x, y m),
    its attitude loops ``tc_scale`` times slower than its defaults."""
    limits = AirframeLimits.from_scenario(sc)
    if name == "arduplane":
        from swarm_sitl.autopilots.arduplane import ArduPlanePersonality
        return ArduPlanePersonality(sysid, limits, state_xy, tc_scale=tc_scale)
    if name == "px4":
        from swarm_sitl.autopilots.px4 import Px4Personality
        return Px4Personality(sysid, limits, state_xy, tc_scale=tc_scale)
    raise ValueError(f"personality must be one of {PERSONALITIES}, got {name!r}")


__all__ = ["PERSONALITIES", "AirframeLimits", "Personality", "make_personality"]
