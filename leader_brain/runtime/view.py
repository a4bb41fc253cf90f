"""The leader's view of the swarm: everything an observation or a controller may use.

The env builds it from the protocol's deliveries; the leader process builds it from MAVLink
telemetry. Both feed the same :func:`leader_brain.runtime.observation.build_observation`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class LeaderView(NamedTuple):
    """Batched arrays, leading axis ``num_envs``.

    States use the layout of ``swarm_sitl.dynamics``: ``(x_m, y_m, psi_rad, phi_rad,
    speed_mps, w_radps)``.
    """

    own: np.ndarray
    """``(N, 6)`` the leader's own state"""
    followers: np.ndarray
    """``(N, 5, 6)`` each follower's state as last delivered to the leader"""
    age_s: np.ndarray
    """``(N, 5)`` seconds since that delivery (0 = fresh this step)"""
    ref_heading_rad: np.ndarray
    """``(N,)`` heading the slot bearings are measured from"""
    target: np.ndarray
    """``(N, 3)`` target circle ``(x_m, y_m, radius_m)``"""
    obstacle: np.ndarray
    """``(N, 3)`` obstacle circle ``(x_m, y_m, radius_m)``; radius 0 means none"""


def slot_positions(view: LeaderView, bearing_rad: np.ndarray, length_m: np.ndarray) -> np.ndarray:
    """World positions ``(N, 5, 2)`` of the slots around the leader."""
    ang = view.ref_heading_rad[:, None] + bearing_rad[None, :]
    offs = np.stack([np.cos(ang), np.sin(ang)], axis=-1) * length_m[None, :, None]
    pos: np.ndarray = view.own[:, None, :2] + offs
    return pos
