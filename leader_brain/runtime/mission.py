"""What the leader knows of its task: slots, flight limits, radio range and decision step.

This is the deployable side of a scenario: plain numbers, built from a ``Scenario`` by
``leader_brain.bridge.mission_from_scenario`` or loaded from JSON by the leader process,
which must not import ``swarm_sitl``. Frames: x east, y north, headings counter-clockwise from east.
An episode's target and obstacle are not here: they are drawn per episode and travel with
the flight plan (``leader_brain.runtime.fly.FlightPlan``).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

from follower_firmware.kinematics import FlightLimits


@dataclass(frozen=True)
class Mission:
    """Task geometry and limits the observation builder and controllers need."""

    task: str
    slot_bearing_rad: tuple[float, ...]
    """goal slot baselines, counter-clockwise from the reference heading"""
    slot_length_m: tuple[float, ...]
    slot_frame: str
    """'world': reference heading is the initial one; 'leader': the leader's current heading"""
    cruise_speed_mps: float
    limits: FlightLimits
    d_com_m: float
    dt_s: float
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
        data["limits"] = FlightLimits(**data["limits"])
        return cls(**data)

    @classmethod
    def load(cls, path: Path) -> Mission:
        """Read a mission JSON file."""
        return cls.from_json(Path(path).read_text())
