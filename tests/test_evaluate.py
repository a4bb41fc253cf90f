"""Evaluation metrics against hand-computed flights: the change task's delta_x (Eq. 44)
and the obstacle clearance."""

from __future__ import annotations

import pytest

from leader_brain.learning.evaluate import evaluate
from leader_brain.runtime.controllers import none_controller
from swarm_sitl.model.config import load_scenario

STRAIGHT = ["randomization.enabled=false", "noise.sigma_xy_mps=0", "noise.sigma_psi_radps=0",
            "noise.sigma_phi_radps=0"]
"""the fixed default start with no noise: with no control every UAV flies due north"""


def test_delta_x_of_a_straight_flight_against_hand_computed_offsets() -> None:
    sc = load_scenario("change", STRAIGHT)
    stats = evaluate(lambda view, core: none_controller(view), sc, 2, seed=0).stats
    # Heading north, wings at +-60 deg: |x0 - xi| = 20 cos 30, 40 cos 30 on each side, 0
    # for the follower behind: mean (2 * 17.3205 + 2 * 34.6410 + 0) / 5 = 20.7846 m, constant.
    assert stats["delta_x_m"] == pytest.approx(20.7846, abs=1e-3)
    assert stats["delta_x_eq44_m"] == pytest.approx(207.846, abs=1e-2)  # Eq. 44: a sum
    assert stats["obstacle_clearance_min_m"] is None


def test_obstacle_clearance_of_a_straight_flight() -> None:
    # Follower 4 flies x = 200 + 40 cos 30 = 234.641 through y = -380 + 7.5 k; put the
    # obstacle's centre level with one of its samples, 65.359 m east of it.
    sc = load_scenario("obstacle", STRAIGHT + ["obstacle.x_m=300.0", "obstacle.y_m=-5.0"])
    stats = evaluate(lambda view, core: none_controller(view), sc, 1, seed=0).stats
    assert stats["obstacle_clearance_min_m"] == pytest.approx(65.359 - 25.0, abs=1e-3)
    assert stats["obstacle_hit_rate"] == 0.0
