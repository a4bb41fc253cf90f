"""What every layer agrees on: the swarm's size, the leader's index, angle wrapping and the
heading rate of a coordinated turn.

This is the lowest module of the stack, so the firmware, the world (``swarm_sitl``) and the
leader's runtime all take these from here rather than each defining its own.
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np

NUM_UAVS = 6
"""the leader (node 0, sysid 1) and five followers"""
NUM_FOLLOWERS = NUM_UAVS - 1
LEADER = 0
"""node index of the leader; a node's MAVLink system id is its index + 1"""
G_MPS2 = 9.81
"""gravity of the telemetry mappings (the model's own ``g_mps2`` is a scenario field)"""


@overload
def wrap_angle(angle_rad: float) -> float: ...
@overload
def wrap_angle(angle_rad: np.ndarray) -> np.ndarray: ...
def wrap_angle(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """Angles wrapped into [-pi, pi) (scalars or arrays)."""
    if isinstance(angle_rad, float):
        # Python's float modulo is numpy's (fmod, then the divisor's sign): the same bits,
        # without numpy's cost on one number
        return (angle_rad + math.pi) % (2 * math.pi) - math.pi
    return np.mod(angle_rad + np.pi, 2 * np.pi) - np.pi


def yaw_rate_ned_radps(speed_mps: float, roll_rad: float, g_mps2: float = G_MPS2) -> float:
    """Clockwise heading rate ``(g / v) tan(phi)`` of a coordinated turn; 0 at rest.

    The model's counter-clockwise ``dpsi/dt`` is its negative (docs/design.md, "The model").
    """
    return g_mps2 / speed_mps * math.tan(roll_rad) if speed_mps > 0 else 0.0
