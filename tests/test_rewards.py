"""Each reward term against a hand-computed value, and the paper's corrections
(docs/paper.md, "Corrections")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from leader_brain.learning import rewards
from swarm_sitl.model import outcome


def _pos(*xy: tuple[float, float]) -> np.ndarray:
    return np.array([xy], dtype=float)


SIX = _pos((0, 0), (-10, 10), (-30, 25), (12, 9), (40, 20), (1, -18))
TARGET = np.array([[100.0, 400.0, 40.0]])


def test_formation_error_is_point_to_line_distance() -> None:
    # Heading north, bearing +60 deg: the baseline points at 150 deg in the world frame.
    bearing = np.radians([60.0, 60.0, -60.0, -60.0, 180.0])
    length = np.array([20.0, 40.0, 20.0, 40.0, 18.0])
    err = outcome.formation_errors(SIX, np.array([math.pi / 2]), bearing, length)
    # Follower 1 at (-10, 10): along u=(cos150, sin150): 8.660+5 = 13.660; across: |(-10)(0.5)
    # - 10(-0.866)| = |-5 + 8.660| = 3.660. max(3.660, |13.660 - 20|) = 6.340.
    assert err[0, 0] == pytest.approx(6.3397, abs=1e-4)
    # Follower 5 at (1, -18) behind (u = (0, -1)): along 18, across 1: max(1, 0) = 1.
    assert err[0, 4] == pytest.approx(1.0)


def test_eq10_uses_sqrt_one_plus_tan_squared() -> None:
    # A point 10 m off a 60-degree baseline. The corrected point-to-line form gives 10; the
    # printed denominator sqrt(1 + tan(60 deg)) = 1.65 instead of 2 would give 12.1.
    ang = math.radians(60.0)
    p = np.array([[[0.0, 0.0], [10 * math.cos(ang + math.pi / 2) + 5 * math.cos(ang),
                                10 * math.sin(ang + math.pi / 2) + 5 * math.sin(ang)]]
                  + [[0.0, -50.0 * k] for k in range(1, 5)]])
    err = outcome.formation_errors(p, np.array([0.0]), np.radians([60.0, 0, 0, 0, 0]),
                                  np.array([5.0, 1, 1, 1, 1]))
    assert err[0, 0] == pytest.approx(10.0)


def test_exploration_term_is_chebyshev_distance_for_all_six() -> None:
    r = rewards.exploration_terms(SIX, TARGET)
    assert r.shape == (1, 6)
    assert r[0, 0] == -400.0  # max(|0-100|, |0-400|)
    assert r[0, 4] == -380.0  # max(60, 380)


def test_obstacle_exploration_term() -> None:
    obs = np.array([[5.0, 7.0, 3.0]])
    r = rewards.obstacle_exploration_terms(SIX, obs)
    assert r[0, 0] == 5.0  # min(|0-5|, |0-7|)
    assert r[0, 3] == 2.0  # min(7, 2)


def test_obstacle_hit_only_inside_the_circle() -> None:
    # docs/paper.md, "Corrections", Eq. 45: -10000 inside the obstacle, not outside.
    inside = outcome.inside_obstacle(SIX, np.array([[12.0, 9.0, 0.5]]))
    outside = outcome.inside_obstacle(SIX, np.array([[200.0, 9.0, 5.0]]))
    none = outcome.inside_obstacle(SIX, np.array([[12.0, 9.0, 0.0]]))
    assert inside.tolist() == [True] and outside.tolist() == [False] and none.tolist() == [False]
    err = np.zeros((1, 5))
    r = rewards.paper_reward("obstacle", SIX, err, TARGET, np.array([[12.0, 9.0, 0.5]]),
                             np.array([False]), np.array([False]), inside, 1e4, 1e4)
    r_free = rewards.paper_reward("obstacle", SIX, err, TARGET, np.array([[12.0, 9.0, 0.5]]),
                                  np.array([False]), np.array([False]), outside, 1e4, 1e4)
    assert r.total[0] - r_free.total[0] == -1e4


def test_change_task_formation_term_is_a_cost() -> None:
    # docs/paper.md, "Corrections", Eq. 41-42: -|x0 - xi|, not +.
    r = rewards.column_terms(SIX)
    assert r.tolist() == [[-10.0, -30.0, -12.0, -40.0, -1.0]]


def test_paper_reward_sums_and_destination_bonus_on_entering() -> None:
    # docs/paper.md, "Corrections", Eq. 13: +10000 when the leader enters the target.
    err = np.array([[1.0, 2.0, 3.0, 4.0, 5.0]])
    no = np.array([False])
    base = rewards.paper_reward("keep", SIX, err, TARGET, np.zeros((1, 3)), no, no, no, 1e4, 1e4)
    # Chebyshev distances to (100, 400): 400 + 390 + 375 + 391 + 380 + 418 = 2354.
    assert base.total[0] == pytest.approx(-15.0 - 2354.0)
    assert base.exploration[0] == pytest.approx(-2354.0)
    yes = np.array([True])
    win = rewards.paper_reward("keep", SIX, err, TARGET, np.zeros((1, 3)), yes, no, no, 1e4, 1e4)
    crash = rewards.paper_reward("keep", SIX, err, TARGET, np.zeros((1, 3)), no, yes, no, 1e4,
                                 1e4)
    assert win.total[0] - base.total[0] == 1e4
    assert win.exploration[0] - base.exploration[0] == 1e4
    assert crash.total[0] - base.total[0] == -1e4


def test_default_reward_terms() -> None:
    no, yes = np.array([False]), np.array([True])
    err = np.array([[0.0, 5.0, 10.0, 20.0, 0.0]])
    r = rewards.default_reward(np.array([500.0]), np.array([492.5]), err, no, no, 0.01, 0.02,
                               10.0, 10.0, 50.0)
    # progress 7.5 m * 0.01; cost 0.02 * mean(0, 0.5, 1, 1, 0) = 0.02 * 0.5
    assert r.total[0] == pytest.approx(0.075 - 0.01)
    assert r.exploration[0] == pytest.approx(0.075)
    r = rewards.default_reward(np.array([50.0]), np.array([39.0]), err * 0, yes, no, 0.01, 0.02,
                               10.0, 10.0, 50.0)
    assert r.total[0] == pytest.approx(0.11 + 10.0)
    r = rewards.default_reward(np.array([50.0]), np.array([49.0]), err * 0, no, yes, 0.01, 0.02,
                               10.0, 10.0, 50.0)
    assert r.total[0] == pytest.approx(0.01 - 50.0)
