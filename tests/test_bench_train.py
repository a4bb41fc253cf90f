"""swarm bench train: SB3 with our recipe starts where ours does, missed targets stay honest
in the JSON and the printout, and the profile splits the time by part."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from leader_brain.bench.train import _ratio, format_bench_train, profile_updates
from leader_brain.learning.config import PPOConfig
from leader_brain.learning.envs import FormationVectorEnv
from leader_brain.learning.ppo import PPO
from leader_brain.learning.sb3_recipe import recipe_actor, recipe_ppo

SMALL = PPOConfig(num_envs=8, n_steps=16, minibatch_size=64, epochs=2)


def test_sb3_with_our_recipe_starts_from_our_weights_and_folds_rollouts_into_our_norm() -> None:
    model, norm_update = recipe_ppo(SMALL, "keep", seed=5)
    ours = PPO(SMALL, FormationVectorEnv(num_envs=SMALL.num_envs, task="keep"), 5)
    for a, b in zip(recipe_actor(model).parameters(), ours.actor.parameters(), strict=True):
        assert torch.equal(a, b)
    assert model.n_steps == SMALL.n_steps and model.batch_size == SMALL.minibatch_size
    assert model.n_envs == SMALL.num_envs and model.n_epochs == SMALL.epochs
    model.learn(3 * SMALL.rollout_size, callback=norm_update)
    # Each rollout is folded in after its update; the third waits for the next rollout.
    assert recipe_actor(model).norm.count.item() == pytest.approx(2 * SMALL.rollout_size, abs=1)


def test_a_residual_recipe_is_refused() -> None:
    with pytest.raises(ValueError, match="residual"):
        recipe_ppo(dataclasses.replace(SMALL, residual="slot"), "keep", seed=0)


def test_a_peer_that_misses_the_cap_gives_a_lower_bound_not_a_ratio() -> None:
    assert _ratio(30.0, 10.0, 120.0) == (3.0, None, False)
    assert _ratio(None, 10.0, 120.0) == (None, 12.0, True)
    assert _ratio(None, None, 120.0) == (None, None, False)


def test_printout_says_not_reached_and_lower_bound() -> None:
    r = {"like_for_like_steps": 2048, "ours_steps_per_s": 5000.0, "sb3_steps_per_s": 1500.0,
         "like_for_like_ratio": 3.33, "cap_s": 120.0, "ours_time_to_95_s": 40.0,
         "ours_train_steps_per_s": 4000.0, "sb3_recipe_train_steps_per_s": 3000.0,
         "sb3_recipe_time_to_95_s": None, "recipe_time_to_quality_ratio": None,
         "recipe_time_to_quality_ratio_lower_bound": 3.0,
         "sb3_time_to_95_s": None, "time_to_quality_ratio": 3.0,
         "time_to_quality_ratio_is_lower_bound": True, "profile_updates": 2,
         "profile_update_share": 0.8, "profile_rollout_parts": {"env step": 0.5},
         "profile_update_parts": {"backward": 0.3}}
    text = format_bench_train(r)
    assert "> 120 s (not reached)" in text and "> 3.00 (lower bound)" in text
    assert "update 80 %" in text and "backward 30 %" in text


def test_profile_splits_rollout_and_update_by_part() -> None:
    torch.set_num_threads(1)
    prof = profile_updates(1, seed=0)
    assert 0.0 < prof["profile_update_share"] < 1.0
    for phase in ("rollout", "update"):
        parts = prof[f"profile_{phase}_parts"]
        assert all(v >= 0 for v in parts.values())
        assert sum(parts.values()) == pytest.approx(1.0, abs=0.02)
    assert prof["profile_rollout_parts"]["env step"] > 0.1
    assert prof["profile_update_parts"]["backward"] > 0.05


def test_the_two_worker_run_trains_on_two_threads_and_reports_both() -> None:
    from leader_brain.bench.train_workers import format_worker_scaling, worker_scaling

    seen: list[int] = []

    def run() -> dict:
        seen.append(torch.get_num_threads())
        return {"t95": 20.0, "steps": 4000, "train_s": 20.0}

    before = torch.get_num_threads()
    r = worker_scaling(run, {"t95": None, "steps": 3000, "train_s": 30.0})
    assert seen == [2] and torch.get_num_threads() == before
    assert r["ours_time_to_95_s_by_workers"] == {"1": None, "2": 20.0}
    assert r["workers_time_to_95_speedup"] is None  # one side missed the cap: no ratio
    assert r["workers_steps_per_s_speedup"] == pytest.approx(2.0)
    line = format_worker_scaling({**r, "cap_s": 120.0})[0]
    assert "1 worker > 120 s (not reached)" in line and "2 workers 20.0 s" in line
