"""The slot maths every follower computes on board (``follower_firmware.slot_tracking``):
the centralized slot controller's follower rows and inner loops, moved without a bit
changed, and a follower's own command from its own table."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from random_views import random_views

from follower_firmware.slot_tracking import local_slot_actions
from leader_brain.bridge import mission_from_scenario
from leader_brain.runtime.controllers import (
    ColumnMergeController,
    GreedyController,
    ObstacleAvoidController,
    SlotController,
    make_controller,
)
from swarm_sitl.model.config import load_scenario

CONTROLLERS_SHA256 = "ac0a7b3517dda6203bf1f95c1d1718df55364ee30d1ee5db6f6d445e7163f545"
"""the scripted controllers' outputs on ``random_views``, computed at 904b14f, before the
slot maths moved into ``follower_firmware.slot_tracking``"""


def test_the_scripted_controllers_fly_as_before_the_slot_maths_moved() -> None:
    """Bit for bit: slot (default and other gains), greedy, and the change and obstacle
    baselines over six decisions each."""
    outs = []
    for task in ("keep", "change", "obstacle"):
        m = mission_from_scenario(load_scenario(task))
        for seed in range(4):
            v = random_views(seed)
            outs += [SlotController(m)(v), GreedyController(m)(v),
                     SlotController(m, slot_gain_per_s=0.5, roll_gain_per_s=2.0)(v)]
            for ctrl in (ColumnMergeController(m), ObstacleAvoidController(m)):
                for k in range(6):
                    outs.append(ctrl(v._replace(own=v.own + k * 0.3,
                                                followers=v.followers + k * 0.2)))
    digest = hashlib.sha256(b"".join(np.ascontiguousarray(o).tobytes() for o in outs))
    assert digest.hexdigest() == CONTROLLERS_SHA256


@pytest.mark.parametrize(("task", "frame"), [("keep", "world"), ("keep", "leader"),
                                             ("obstacle", "world")])
def test_on_true_tables_each_followers_command_is_the_slot_controllers_row(
        task: str, frame: str) -> None:
    """Every table equal to the true states: each follower's own command is the task's slot
    controller's row on the true-state view, to the bit, alone or with the others."""
    m = mission_from_scenario(load_scenario(task, [f"formation.slot_frame={frame}"]))
    for seed in range(3):
        v = random_views(seed)
        states = np.concatenate([v.own[:, None], v.followers], axis=1)
        known = np.repeat(states[:, None], 6, axis=1)
        heading = v.own[:, 2] if frame == "leader" else v.ref_heading_rad
        want = make_controller("slot", m)(v._replace(ref_heading_rad=heading))
        np.testing.assert_array_equal(local_slot_actions(known, v.ref_heading_rad, m),
                                      want[:, 1:])
        np.testing.assert_array_equal(
            local_slot_actions(known, v.ref_heading_rad, m, np.array([3]))[:, 0], want[:, 3])


def test_a_follower_tracks_the_leader_as_it_knows_it() -> None:
    """A follower's command moves with its own table's leader entry only; the leader's row
    is not a follower's to compute."""
    m = mission_from_scenario(load_scenario("keep"))
    v = random_views(0, 8)
    states = np.concatenate([v.own[:, None], v.followers], axis=1)
    known = np.repeat(states[:, None], 6, axis=1)
    before = local_slot_actions(known, v.ref_heading_rad, m)
    known[:, 2, 0, 1] += 15.0  # follower 2 believes the leader 15 m further north
    after = local_slot_actions(known, v.ref_heading_rad, m)
    changed = np.any(after != before, axis=(0, 2))
    assert changed.tolist() == [False, True, False, False, False]
    with pytest.raises(ValueError, match="leader's row is its slot controller's"):
        local_slot_actions(known, v.ref_heading_rad, m, np.array([0, 1]))
