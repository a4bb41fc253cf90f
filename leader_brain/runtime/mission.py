"""What the leader knows of its task: slots, target, obstacle and vehicle limits.

This is the deployable side of a scenario: plain numbers, built from a ``Scenario`` by
``leader_brain.bridge.mission_from_scenario`` or loaded from JSON by the leader process,
which must not import ``swarm_sitl``. Frames: x east, y north, headings counter-clockwise from east.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path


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
    substeps: int = 5
    """integration substeps per decision step (the leader's state prediction uses them)"""
    command_delay_s: float = 0.0
    """with radio delay: the leader's estimate of a setpoint's delay to its follower; it
    predicts the followers to that far past each decision, when the setpoint takes effect
    (``swarm_sitl.model.radio_model.expected_command_delay_s``)"""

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
