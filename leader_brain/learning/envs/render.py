"""Top-down frames of a formation (``render_mode="rgb_array"``), drawn with numpy alone.

North is up and east is right (the world frame of ``configs/scenarios``: x east, y north).
The view is centred on the leader and ``2 * HALF_EXTENT_M`` wide, which holds every slot and
the radio range. Drawn, back to front: the target circle and the obstacle (when in view; an
out-of-view target is a marker on the border in its direction), radio links (pairs within
``d_com_m``), the goal slots (rings), then the UAVs (filled disks with a heading tick; the
leader larger and blue). A frame costs a few milliseconds of numpy (no display, no extra
dependency).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from follower_firmware.swarm import NUM_UAVS
from leader_brain.learning.core import FormationCore
from leader_brain.runtime.mission import Mission

RENDER_MODES = ("rgb_array",)
RENDER_FPS = 2
"""one frame per decision step of 0.5 s"""
SIZE_PX = 256
HALF_EXTENT_M = 60.0
BACKGROUND = (246, 246, 240)
LEADER = (30, 80, 200)
FOLLOWER = (225, 110, 20)
SLOT = (150, 150, 150)
LINK = (190, 200, 215)
TARGET = (40, 160, 60)
OBSTACLE = (120, 60, 60)


def check_render_mode(render_mode: str | None) -> str | None:
    """``render_mode`` if the envs draw it (None or ``"rgb_array"``), else ValueError."""
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode: {render_mode!r} is not offered; use None or "
                         f"{', '.join(repr(m) for m in RENDER_MODES)}")
    return render_mode


@dataclass(frozen=True)
class Viewport:
    """Where world metres land on the frame."""

    centre_x_m: float
    centre_y_m: float
    m_per_px: float
    size_px: int

    def to_pixel(self, x_m: np.ndarray | float, y_m: np.ndarray | float
                 ) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) as floats: east to the right, north up."""
        half = self.size_px / 2.0
        col = half + (np.asarray(x_m) - self.centre_x_m) / self.m_per_px
        row = half - (np.asarray(y_m) - self.centre_y_m) / self.m_per_px
        return row, col


def viewport_for(uav_state: np.ndarray, size_px: int = SIZE_PX,
                 half_extent_m: float = HALF_EXTENT_M) -> Viewport:
    """The view of one env's UAVs ``(6, >=2)``: centred on the leader (row 0)."""
    return Viewport(float(uav_state[0, 0]), float(uav_state[0, 1]),
                    2.0 * half_extent_m / size_px, size_px)


def slot_positions(uav_state: np.ndarray, ref_heading_rad: float, mission: Mission) -> np.ndarray:
    """The followers' goal slots ``(5, 2)`` in world metres, as ``outcome.formation_errors``
    measures them: from the leader along ``ref_heading + bearing``."""
    ang = ref_heading_rad + np.asarray(mission.slot_bearing_rad)
    length = np.asarray(mission.slot_length_m)
    slots: np.ndarray = (uav_state[0, :2]
                         + length[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1))
    return slots


def draw_formation(uav_state: np.ndarray, target: np.ndarray, obstacle: np.ndarray,
                   ref_heading_rad: float, mission: Mission,
                   size_px: int = SIZE_PX) -> np.ndarray:
    """One frame ``(size_px, size_px, 3)`` uint8 of one env: states ``(6, 6)`` in the
    dynamics layout, target and obstacle ``(x_m, y_m, radius_m)``."""
    view = viewport_for(uav_state, size_px)
    img = np.empty((size_px, size_px, 3), dtype=np.uint8)
    img[:] = BACKGROUND
    _draw_target(img, view, target)
    if obstacle[2] > 0:
        row, col = view.to_pixel(obstacle[0], obstacle[1])
        _disk(img, float(row), float(col), obstacle[2] / view.m_per_px, OBSTACLE)
    rows, cols = view.to_pixel(uav_state[:, 0], uav_state[:, 1])
    gap = uav_state[:, None, :2] - uav_state[None, :, :2]
    linked = np.triu(np.hypot(gap[..., 0], gap[..., 1]) <= mission.d_com_m, k=1)
    for a, b in zip(*np.nonzero(linked), strict=True):
        _line(img, (rows[a], cols[a]), (rows[b], cols[b]), LINK)
    slots = slot_positions(uav_state, ref_heading_rad, mission)
    s_rows, s_cols = view.to_pixel(slots[:, 0], slots[:, 1])
    for r, c in zip(s_rows, s_cols, strict=True):
        _disk(img, float(r), float(c), 4.0, SLOT, ring=True)
    for k in range(NUM_UAVS - 1, -1, -1):  # the leader last, on top
        colour, radius = (LEADER, 5.0) if k == 0 else (FOLLOWER, 4.0)
        psi = uav_state[k, 2]
        tip = (rows[k] - 2.2 * radius * np.sin(psi), cols[k] + 2.2 * radius * np.cos(psi))
        _line(img, (rows[k], cols[k]), tip, colour)
        _disk(img, float(rows[k]), float(cols[k]), radius, colour)
    return img


def render_core(core: FormationCore, env: int, size_px: int = SIZE_PX) -> np.ndarray:
    """The frame of sub-env ``env`` of a core."""
    ref = float(core.view().ref_heading_rad[env])
    return draw_formation(np.asarray(core.state[env], dtype=float), core.target[env],
                          core.obstacle[env], ref, core.mission, size_px)


def _draw_target(img: np.ndarray, view: Viewport, target: np.ndarray) -> None:
    row, col = (float(v) for v in view.to_pixel(target[0], target[1]))
    radius_px = target[2] / view.m_per_px
    size = view.size_px
    if -radius_px <= row < size + radius_px and -radius_px <= col < size + radius_px:
        _disk(img, row, col, radius_px, TARGET, ring=True, width=2.0)
        return
    # Out of view: a marker on the border, in the target's direction from the centre.
    half = size / 2.0
    d_row, d_col = row - half, col - half
    scale = (half - 6.0) / max(abs(d_row), abs(d_col))
    _disk(img, half + d_row * scale, half + d_col * scale, 4.0, TARGET)


def _disk(img: np.ndarray, row: float, col: float, radius: float,
          colour: tuple[int, int, int], ring: bool = False, width: float = 1.5) -> None:
    """Paint a filled disk (or a ring ``width`` px thick), clipped to the frame."""
    h, w = img.shape[:2]
    r0, r1 = max(int(np.floor(row - radius)), 0), min(int(np.ceil(row + radius)) + 1, h)
    c0, c1 = max(int(np.floor(col - radius)), 0), min(int(np.ceil(col + radius)) + 1, w)
    if r0 >= r1 or c0 >= c1:
        return
    rr, cc = np.ogrid[r0:r1, c0:c1]
    dist = np.sqrt((rr - row) ** 2 + (cc - col) ** 2)
    inside = dist <= radius
    if ring:
        inside &= dist >= radius - width
    img[r0:r1, c0:c1][inside] = colour


def _line(img: np.ndarray, start: tuple[float, float], end: tuple[float, float],
          colour: tuple[int, int, int]) -> None:
    """Paint a one-pixel line, clipped to the frame."""
    h, w = img.shape[:2]
    n = int(max(abs(end[0] - start[0]), abs(end[1] - start[1]))) + 2
    rows = np.rint(np.linspace(start[0], end[0], n)).astype(int)
    cols = np.rint(np.linspace(start[1], end[1], n)).astype(int)
    keep = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    img[rows[keep], cols[keep]] = colour
