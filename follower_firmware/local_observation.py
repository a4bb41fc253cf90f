"""What one UAV of a decentralized formation (``ppo-exp-dec``, ``ippo``) observes: numpy only.

It lives with the firmware because each follower builds its own row on board, from what its
own radio delivered (``follower_firmware.dec_pilot``); the env and the leader build theirs
with the same function.

Each of the six agents acts on what it can know locally (docs/learning.md, "Decentralized
rows"): its own true state, the other five UAVs' states as its radio delivered them (with the
age of each), and the task geometry (target, obstacle, its slot in the formation). Everything
is in the agent's own heading frame and scaled to order one, as the leader's centralized
observation is (``leader_brain.runtime.observation``), then clipped to +-OBS_CLIP.

Layout (``LOCAL_OBS_DIM`` = 9 + 2 + 5 * 9 + 6):

* own (9): target forward/left, distance to the target edge, roll, roll rate, speed offset
  from cruise, obstacle forward/left and radius;
* slot (2): a follower's slot error forward/left, its slot placed on the leader's state as
  it knows it (zeros for the leader);
* per other UAV (9 each, in index order without the agent itself): position forward/left,
  velocity forward/left relative to the agent, roll, roll rate, speed offset from the
  agent, heading offset, age of the known state in seconds;
* agent id (6): one-hot of the agent's index, so one shared actor can tell the agents apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from follower_firmware.kinematics import FlightLimits
from follower_firmware.policy_file import OBS_CLIP
from follower_firmware.swarm import NUM_UAVS, wrap_angle

OWN_FEATURES = 9
SLOT_FEATURES = 2
OTHER_FEATURES = 9
LOCAL_OBS_DIM = OWN_FEATURES + SLOT_FEATURES + (NUM_UAVS - 1) * OTHER_FEATURES + NUM_UAVS

_TARGET_SCALE_M = 400.0
_POS_SCALE_M = 20.0
_VEL_SCALE_MPS = 5.0
_OBS_SCALE_M = 100.0



class SlotTask(Protocol):
    """What the builder reads of a task: the leader's ``Mission`` has it, and so has a
    follower's :class:`LocalTask`."""

    @property
    def limits(self) -> FlightLimits: ...
    @property
    def cruise_speed_mps(self) -> float: ...
    @property
    def slot_frame(self) -> str: ...
    @property
    def slot_bearing_rad(self) -> tuple[float, ...]: ...
    @property
    def slot_length_m(self) -> tuple[float, ...]: ...


@dataclass(frozen=True)
class LocalTask:
    """The task geometry a follower is told at start (no leader-side runtime needed)."""

    limits: FlightLimits
    cruise_speed_mps: float
    slot_frame: str
    slot_bearing_rad: tuple[float, ...]
    slot_length_m: tuple[float, ...]
    dt_s: float
    """the decision step (a residual's slot command is deadbeat over one,
    ``follower_firmware.slot_tracking``)"""


_OTHERS = np.array([[j for j in range(NUM_UAVS) if j != i] for i in range(NUM_UAVS)])
"""``(6, 5)``: the other UAVs of each agent, in index order"""


def _to_frame(dx: np.ndarray, dy: np.ndarray, c: np.ndarray,
              s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World vectors into a heading frame (forward, left), given cos/sin of the heading."""
    return c * dx + s * dy, c * dy - s * dx


def slot_points(lead: np.ndarray, ref_heading_rad: np.ndarray, followers: np.ndarray,
                mission: SlotTask) -> tuple[np.ndarray, np.ndarray]:
    """World positions ``(x, y)``, each ``(N, F)``, of the slots of ``followers`` ``(F,)``
    (indices 1..5), each hung on the leader's state ``lead`` ``(N, F, 6)`` as that follower
    knows it: in the leader's heading frame, or in the frame of ``ref_heading_rad`` ``(N,)``
    when the mission's slots are not in the leader's."""
    ref = lead[..., 2] if mission.slot_frame == "leader" else ref_heading_rad[:, None]
    ang = ref + np.asarray(mission.slot_bearing_rad)[followers - 1][None, :]
    length = np.asarray(mission.slot_length_m)[followers - 1][None, :]
    return lead[..., 0] + np.cos(ang) * length, lead[..., 1] + np.sin(ang) * length


def local_observations(known: np.ndarray, age_s: np.ndarray, target: np.ndarray,
                       obstacle: np.ndarray, ref_heading_rad: np.ndarray,
                       mission: SlotTask, agents: np.ndarray | None = None) -> np.ndarray:
    """The observations ``(N, A, LOCAL_OBS_DIM)`` float32 of ``agents`` (all six by default).

    ``known[n, i, j]`` is UAV j's state ``(x, y, psi, phi, v, w)`` as agent i knows it (its
    own on the diagonal) and ``age_s[n, i, j]`` its age; ``target`` and ``obstacle`` are
    ``(N, 3)`` (x, y, radius), ``ref_heading_rad`` ``(N,)`` the slot frame's heading when
    the mission's slots are not in the leader's frame. One vehicle computes its own row
    only (``agents=np.array([i])``); the rows do not depend on each other.
    """
    n = known.shape[0]
    idx = np.arange(NUM_UAVS) if agents is None else np.asarray(agents)
    a = idx.size
    own = known[:, idx, idx]  # (N, A, 6)
    out = np.zeros((n, a, LOCAL_OBS_DIM), dtype=np.float32)
    x, y, psi, phi, v, w = (own[..., k] for k in range(6))
    c, s = np.cos(psi), np.sin(psi)
    lim = mission.limits
    tf, tl = _to_frame(target[:, None, 0] - x, target[:, None, 1] - y, c, s)
    of, ol = _to_frame(obstacle[:, None, 0] - x, obstacle[:, None, 1] - y, c, s)
    has_obs = (obstacle[:, 2] > 0)[:, None]
    out[..., 0] = tf / _TARGET_SCALE_M
    out[..., 1] = tl / _TARGET_SCALE_M
    out[..., 2] = (np.sqrt(tf * tf + tl * tl) - target[:, None, 2]) / _TARGET_SCALE_M
    out[..., 3] = phi / lim.phi_max_rad
    out[..., 4] = w / lim.w_max_radps
    out[..., 5] = (v - mission.cruise_speed_mps) / _VEL_SCALE_MPS
    out[..., 6] = np.where(has_obs, of / _OBS_SCALE_M, 0.0)
    out[..., 7] = np.where(has_obs, ol / _OBS_SCALE_M, 0.0)
    out[..., 8] = np.broadcast_to(obstacle[:, None, 2] / _OBS_SCALE_M, (n, a))

    # A follower's slot hangs off the leader as that follower knows the leader.
    fol = np.flatnonzero(idx > 0)
    if fol.size:
        sx, sy = slot_points(known[:, idx[fol], 0], ref_heading_rad, idx[fol], mission)
        ef, el = _to_frame(sx - x[:, fol], sy - y[:, fol], c[:, fol], s[:, fol])
        out[:, fol, OWN_FEATURES] = ef / _POS_SCALE_M
        out[:, fol, OWN_FEATURES + 1] = el / _POS_SCALE_M

    other = known[:, idx[:, None], _OTHERS[idx]]  # (N, A, 5, 6)
    other_age = age_s[:, idx[:, None], _OTHERS[idx]]
    ox, oy, opsi, ophi, ov, ow = (other[..., k] for k in range(6))
    cc, ss = c[..., None], s[..., None]
    pf, pl = _to_frame(ox - x[..., None], oy - y[..., None], cc, ss)
    vf, vl = _to_frame(ov * np.cos(opsi) - (v * c)[..., None],
                       ov * np.sin(opsi) - (v * s)[..., None], cc, ss)
    per = np.empty((n, a, NUM_UAVS - 1, OTHER_FEATURES))
    per[..., 0] = pf / _POS_SCALE_M
    per[..., 1] = pl / _POS_SCALE_M
    per[..., 2] = vf / _VEL_SCALE_MPS
    per[..., 3] = vl / _VEL_SCALE_MPS
    per[..., 4] = ophi / lim.phi_max_rad
    per[..., 5] = ow / lim.w_max_radps
    per[..., 6] = (ov - v[..., None]) / _VEL_SCALE_MPS
    per[..., 7] = wrap_angle(opsi - psi[..., None]) / np.pi
    per[..., 8] = other_age
    out[..., OWN_FEATURES + SLOT_FEATURES:-NUM_UAVS] = per.reshape(n, a, -1)
    out[..., -NUM_UAVS:] = np.eye(NUM_UAVS, dtype=np.float32)[idx]
    return np.clip(out, -OBS_CLIP, OBS_CLIP, out=out)
