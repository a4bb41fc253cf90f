"""Scripted flights: outcomes over 200 noisy episodes and the reward-mode ranking."""

from __future__ import annotations

import numpy as np
import pytest

from leader_brain.commands.eval import DEFAULT_EVAL_SEED, controller_act_fn
from leader_brain.learning.evaluate import evaluate
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.outcome import Outcome


def _eval(name: str, overrides: list[str], episodes: int = 200, task: str = "keep"):
    sc = load_scenario(task, overrides)
    act, _ = controller_act_fn(name, sc)
    return evaluate(act, sc, episodes, DEFAULT_EVAL_SEED)


def test_no_control_breaks_up_in_most_episodes() -> None:
    res = _eval("none", [])
    failed = res.stats["collision_rate"] + res.stats["comm_failure_rate"]
    assert failed > 0.9


@pytest.mark.parametrize("overrides", [[], ["randomization.enabled=false"]])
def test_slot_reaches_the_target_in_95_percent(overrides: list[str]) -> None:
    res = _eval("slot", overrides)
    assert res.stats["success_rate"] >= 0.95
    assert res.stats["collision_rate"] + res.stats["comm_failure_rate"] <= 0.02


CRASHES = (Outcome.COLLISION, Outcome.COMM_FAILURE, Outcome.OBSTACLE)


def _returns_by_outcome(mode: str, task: str = "keep") -> tuple[np.ndarray, ...]:
    """Returns of successes, of crashes and of the other flights (timeouts)."""
    ok, bad, other = [], [], []
    for name in ("slot", "none", "greedy"):
        res = _eval(name, [f"reward.mode={mode}"], episodes=60, task=task)
        crashed = np.isin(res.outcome, CRASHES)
        ok.append(res.returns[res.outcome == Outcome.SUCCESS])
        bad.append(res.returns[crashed])
        other.append(res.returns[~crashed & (res.outcome != Outcome.SUCCESS)])
    return np.concatenate(ok), np.concatenate(bad), np.concatenate(other)


@pytest.mark.parametrize("task", ["keep", "change", "obstacle"])
def test_default_mode_ranks_every_success_above_every_crash(task: str) -> None:
    success, crash, other = _returns_by_outcome("default", task)
    assert success.size > 0 and crash.size > 0
    assert success.min() > crash.max()
    if other.size:
        assert other.min() > crash.max()


def test_paper_mode_pays_an_early_crash_better_than_success() -> None:
    success, crash, _ = _returns_by_outcome("paper")
    assert success.size > 0 and crash.size > 0
    assert crash.max() > success.min()
    assert np.median(crash) > np.median(success)
