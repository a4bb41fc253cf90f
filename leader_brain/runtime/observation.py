"""The observation builder: one function, used unchanged by the env and the leader process.

Features follow docs/design.md, "The algorithm": raw world coordinates learn poorly, so
everything is relative and in a body frame, then scaled to order one and clipped to +-OBS_CLIP.

Layout (``OBS_DIM`` = 9 + 5 * 10):

* leader (9): target forward/left in the leader frame, distance to the target edge,
  roll, roll rate, speed offset from cruise, obstacle forward/left and radius.
* per follower (10 each, in index order 1..5): slot error forward/left in the follower's
  heading frame, velocity relative to the leader in that frame, roll, roll rate, speed
  offset from the leader, heading offset from the leader, distance to the leader, and the
  age of the delivered state.

One env (the leader's every decision) is computed in Python floats, more envs on arrays:
the same operations in the same order, so the same float32 bits (a test compares them);
on arrays of one, numpy's fixed cost per call was most of the leader's observation time.
"""

from __future__ import annotations

import math
from typing import TypeVar

import numpy as np

from follower_firmware.policy_file import OBS_CLIP
from follower_firmware.swarm import NUM_FOLLOWERS, wrap_angle
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.view import LeaderView, slot_positions

LEADER_FEATURES = 9
FOLLOWER_FEATURES = 10
OBS_DIM = LEADER_FEATURES + NUM_FOLLOWERS * FOLLOWER_FEATURES

_TARGET_SCALE_M = 400.0
_SLOT_SCALE_M = 20.0
_VEL_SCALE_MPS = 5.0
_OBS_SCALE_M = 100.0


_V = TypeVar("_V", float, np.ndarray)


def _to_frame(dx: _V, dy: _V, c: _V, s: _V) -> tuple[_V, _V]:
    """Rotate world vectors into a heading frame (forward, left), given cos/sin of it."""
    return c * dx + s * dy, c * dy - s * dx


def build_observation(view: LeaderView, mission: Mission) -> np.ndarray:
    """Normalized observation ``(N, OBS_DIM)`` float32 from the leader's view."""
    if view.own.shape[0] == 1:
        return _one_observation(view, mission)
    return _batch_observation(view, mission)


def _batch_observation(view: LeaderView, mission: Mission) -> np.ndarray:
    """:func:`build_observation` on arrays, for any number of envs."""
    own, fol = view.own, view.followers
    n = own.shape[0]
    out = np.empty((n, OBS_DIM), dtype=np.float32)
    lead = out[:, :LEADER_FEATURES]
    per = out[:, LEADER_FEATURES:].reshape(n, NUM_FOLLOWERS, FOLLOWER_FEATURES)

    lx, ly, lpsi, lphi, lv, lw = (own[:, k] for k in range(6))
    lc, ls = np.cos(lpsi), np.sin(lpsi)
    tf, tl = _to_frame(view.target[:, 0] - lx, view.target[:, 1] - ly, lc, ls)
    of, ol = _to_frame(view.obstacle[:, 0] - lx, view.obstacle[:, 1] - ly, lc, ls)
    has_obs = view.obstacle[:, 2] > 0
    lead[:, 0] = tf / _TARGET_SCALE_M
    lead[:, 1] = tl / _TARGET_SCALE_M
    lead[:, 2] = (np.sqrt(tf * tf + tl * tl) - view.target[:, 2]) / _TARGET_SCALE_M
    lead[:, 3] = lphi / mission.limits.phi_max_rad
    lead[:, 4] = lw / mission.limits.w_max_radps
    lead[:, 5] = (lv - mission.cruise_speed_mps) / _VEL_SCALE_MPS
    lead[:, 6] = np.where(has_obs, of / _OBS_SCALE_M, 0.0)
    lead[:, 7] = np.where(has_obs, ol / _OBS_SCALE_M, 0.0)
    lead[:, 8] = view.obstacle[:, 2] / _OBS_SCALE_M

    slots = slot_positions(view, np.asarray(mission.slot_bearing_rad),
                           np.asarray(mission.slot_length_m))
    fx, fy, fpsi, fphi, fv, fw = (fol[..., k] for k in range(6))
    fc, fs = np.cos(fpsi), np.sin(fpsi)
    ef, el = _to_frame(slots[..., 0] - fx, slots[..., 1] - fy, fc, fs)
    rvf, rvl = _to_frame((lv * lc)[:, None] - fv * fc, (lv * ls)[:, None] - fv * fs, fc, fs)
    per[..., 0] = ef / _SLOT_SCALE_M
    per[..., 1] = el / _SLOT_SCALE_M
    per[..., 2] = rvf / _VEL_SCALE_MPS
    per[..., 3] = rvl / _VEL_SCALE_MPS
    per[..., 4] = fphi / mission.limits.phi_max_rad
    per[..., 5] = fw / mission.limits.w_max_radps
    per[..., 6] = (fv - lv[:, None]) / _VEL_SCALE_MPS
    per[..., 7] = wrap_angle(fpsi - lpsi[:, None]) / np.pi
    dx, dy = fx - lx[:, None], fy - ly[:, None]
    per[..., 8] = np.sqrt(dx * dx + dy * dy) / mission.d_com_m
    per[..., 9] = view.age_s
    return np.clip(out, -OBS_CLIP, OBS_CLIP, out=out)


def _one_observation(view: LeaderView, mission: Mission) -> np.ndarray:
    """:func:`build_observation` of one env (the leader's every decision) in Python floats.

    The same operations in the same order as the arrays' path, so the same bits (a test
    holds them equal); numpy's fixed cost per call on arrays of one made that path ~5x
    slower than the arithmetic.
    """
    phi_max, w_max = mission.limits.phi_max_rad, mission.limits.w_max_radps
    lx, ly, lpsi, lphi, lv, lw = view.own[0].tolist()
    tx, ty, tr = view.target[0].tolist()
    ox, oy, obs_r = view.obstacle[0].tolist()
    lc, ls = math.cos(lpsi), math.sin(lpsi)
    tf, tl = _to_frame(tx - lx, ty - ly, lc, ls)
    of, ol = _to_frame(ox - lx, oy - ly, lc, ls)
    has_obs = obs_r > 0
    values = [tf / _TARGET_SCALE_M, tl / _TARGET_SCALE_M,
              (math.sqrt(tf * tf + tl * tl) - tr) / _TARGET_SCALE_M,
              lphi / phi_max, lw / w_max,
              (lv - mission.cruise_speed_mps) / _VEL_SCALE_MPS,
              of / _OBS_SCALE_M if has_obs else 0.0, ol / _OBS_SCALE_M if has_obs else 0.0,
              obs_r / _OBS_SCALE_M]
    ref = float(view.ref_heading_rad[0])
    for (fx, fy, fpsi, fphi, fv, fw), bearing, length, age in zip(
            view.followers[0].tolist(), mission.slot_bearing_rad, mission.slot_length_m,
            view.age_s[0].tolist(), strict=True):
        ang = ref + bearing  # slot_positions
        slot_x, slot_y = lx + math.cos(ang) * length, ly + math.sin(ang) * length
        fc, fs = math.cos(fpsi), math.sin(fpsi)
        ef, el = _to_frame(slot_x - fx, slot_y - fy, fc, fs)
        rvf, rvl = _to_frame(lv * lc - fv * fc, lv * ls - fv * fs, fc, fs)
        dx, dy = fx - lx, fy - ly
        values += [ef / _SLOT_SCALE_M, el / _SLOT_SCALE_M, rvf / _VEL_SCALE_MPS,
                   rvl / _VEL_SCALE_MPS, fphi / phi_max, fw / w_max,
                   (fv - lv) / _VEL_SCALE_MPS, wrap_angle(fpsi - lpsi) / math.pi,
                   math.sqrt(dx * dx + dy * dy) / mission.d_com_m, age]
    out = np.array(values, dtype=np.float32).reshape(1, OBS_DIM)
    # np.clip's arithmetic (NaN stays NaN) without its argument handling
    return np.minimum(np.maximum(out, -OBS_CLIP, out=out), OBS_CLIP, out=out)
