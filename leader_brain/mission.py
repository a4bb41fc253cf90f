"""What the leader knows of its task: slots, target, obstacle and vehicle limits.

This is the deployable side of a scenario: plain numbers, built from a ``Scenario`` by the
simulation code or loaded from JSON by the leader process, which must not import
``swarm_sitl``. Frames: x east, y north, headings counter-clockwise from east.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Mission:
    """Task geometry and limits the observation builder and controllers need."""

    task: str
    slot_bearing_rad: tuple[float, ...]
    """goal slot baselines, counter-clockwise from the reference heading"""
    slot_length_m: tuple[float, ...]
    slot_frame: str
    """'world': reference heading is the initial one; 'leader': the leader's current heading"""
    target_x_m: float
    target_y_m: float
    target_radius_m: float
    obstacle_x_m: float
    obstacle_y_m: float
    obstacle_radius_m: float
    cruise_speed_mps: float
    v_min_mps: float
    v_max_mps: float
    phi_max_rad: float
    w_max_radps: float
    a_v_max_mps2: float
    alpha_phi_max_radps2: float
    d_com_m: float
    d_cra_m: float
    dt_s: float
    g_mps2: float = 9.81

    @classmethod
    def from_scenario(cls, sc: Any) -> Mission:
        """Build from a ``swarm_sitl.config.Scenario`` (duck-typed to keep layers apart)."""
        bearing, length = sc.formation.goal_slots
        m = sc.model
        return cls(
            task=sc.task,
            slot_bearing_rad=tuple(math.radians(b) for b in bearing),
            slot_length_m=tuple(length),
            slot_frame=sc.formation.slot_frame,
            target_x_m=sc.target.x_m, target_y_m=sc.target.y_m,
            target_radius_m=sc.target.radius_m,
            obstacle_x_m=sc.obstacle.x_m, obstacle_y_m=sc.obstacle.y_m,
            obstacle_radius_m=sc.obstacle.radius_m,
            cruise_speed_mps=sc.formation.speed_mps,
            v_min_mps=m.v_min_mps, v_max_mps=m.v_max_mps, phi_max_rad=m.phi_max_rad,
            w_max_radps=m.w_max_radps, a_v_max_mps2=m.a_v_max_mps2,
            alpha_phi_max_radps2=m.alpha_phi_max_radps2,
            d_com_m=sc.comm.d_com_m, d_cra_m=sc.comm.d_cra_m, dt_s=m.dt_s, g_mps2=m.g_mps2,
        )

    def to_json(self) -> str:
        """Serialize as JSON."""
        return json.dumps(dataclasses.asdict(self), indent=2)

    @classmethod
    def from_json(cls, text: str) -> Mission:
        """Parse JSON written by :meth:`to_json`."""
        data = json.loads(text)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"mission JSON has unknown keys {sorted(unknown)}")
        for key in ("slot_bearing_rad", "slot_length_m"):
            data[key] = tuple(data[key])
        return cls(**data)

    @classmethod
    def load(cls, path: Path) -> Mission:
        """Read a mission JSON file."""
        return cls.from_json(Path(path).read_text())
