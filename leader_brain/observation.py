"""The observation builder: one function, used unchanged by the env and the leader process.

Features follow DESIGN.md section 6: raw world coordinates learn poorly, so everything is
relative and in a body frame, then scaled to order one and clipped to +-OBS_CLIP.

Layout (``OBS_DIM`` = 9 + 5 * 10):

* leader (9): target forward/left in the leader frame, distance to the target edge,
  roll, roll rate, speed offset from cruise, obstacle forward/left and radius.
* per follower (10 each, in index order 1..5): slot error forward/left in the follower's
  heading frame, velocity relative to the leader in that frame, roll, roll rate, speed
  offset from the leader, heading offset from the leader, distance to the leader, and the
  age of the delivered state.
"""

from __future__ import annotations

import numpy as np

from leader_brain.mission import Mission
from leader_brain.view import LeaderView, slot_positions

LEADER_FEATURES = 9
FOLLOWER_FEATURES = 10
NUM_FOLLOWERS = 5
OBS_DIM = LEADER_FEATURES + NUM_FOLLOWERS * FOLLOWER_FEATURES
OBS_CLIP = 10.0

_TARGET_SCALE_M = 400.0
_SLOT_SCALE_M = 20.0
_VEL_SCALE_MPS = 5.0
_OBS_SCALE_M = 100.0


def _to_frame(dx: np.ndarray, dy: np.ndarray, c: np.ndarray,
              s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotate world vectors into a heading frame (forward, left), given cos/sin of it."""
    return c * dx + s * dy, c * dy - s * dx


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.mod(a + np.pi, 2 * np.pi) - np.pi


def build_observation(view: LeaderView, mission: Mission) -> np.ndarray:
    """Normalized observation ``(N, OBS_DIM)`` float32 from the leader's view."""
    own, fol = view.own, view.followers
    lx, ly, lpsi, lphi, lv, lw = (own[:, k] for k in range(6))
    lc, ls = np.cos(lpsi), np.sin(lpsi)
    tf, tl = _to_frame(view.target[:, 0] - lx, view.target[:, 1] - ly, lc, ls)
    tdist = np.hypot(tf, tl) - view.target[:, 2]
    of, ol = _to_frame(view.obstacle[:, 0] - lx, view.obstacle[:, 1] - ly, lc, ls)
    has_obs = view.obstacle[:, 2] > 0
    leader = np.stack([
        tf / _TARGET_SCALE_M, tl / _TARGET_SCALE_M, tdist / _TARGET_SCALE_M,
        lphi / mission.phi_max_rad, lw / mission.w_max_radps,
        (lv - mission.cruise_speed_mps) / _VEL_SCALE_MPS,
        np.where(has_obs, of / _OBS_SCALE_M, 0.0), np.where(has_obs, ol / _OBS_SCALE_M, 0.0),
        view.obstacle[:, 2] / _OBS_SCALE_M,
    ], axis=-1)

    bearing = np.asarray(mission.slot_bearing_rad)
    length = np.asarray(mission.slot_length_m)
    slots = slot_positions(view, bearing, length)
    fx, fy, fpsi, fphi, fv, fw = (fol[..., k] for k in range(6))
    fc, fs = np.cos(fpsi), np.sin(fpsi)
    ef, el = _to_frame(slots[..., 0] - fx, slots[..., 1] - fy, fc, fs)
    rvf, rvl = _to_frame((lv * lc)[:, None] - fv * fc, (lv * ls)[:, None] - fv * fs, fc, fs)
    dist_leader = np.hypot(fx - lx[:, None], fy - ly[:, None])
    follower = np.stack([
        ef / _SLOT_SCALE_M, el / _SLOT_SCALE_M, rvf / _VEL_SCALE_MPS, rvl / _VEL_SCALE_MPS,
        fphi / mission.phi_max_rad, fw / mission.w_max_radps,
        (fv - lv[:, None]) / _VEL_SCALE_MPS, _wrap(fpsi - lpsi[:, None]) / np.pi,
        dist_leader / mission.d_com_m, view.age_s,
    ], axis=-1)
    obs = np.concatenate([leader, follower.reshape(own.shape[0], -1)], axis=-1)
    return np.clip(obs, -OBS_CLIP, OBS_CLIP).astype(np.float32)
