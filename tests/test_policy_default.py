"""The shipped default policy: present, small, torch-free, and it flies the keep task."""

from __future__ import annotations

import numpy as np

from leader_brain.commands.eval import controller_act_fn, policy_act_fn
from leader_brain.learning.evaluate import evaluate
from leader_brain.runtime.policy import load_policy, shipped_policy_dir
from swarm_sitl.model.config import load_scenario


def test_default_policy_is_small_and_described() -> None:
    size = sum(f.stat().st_size for f in shipped_policy_dir("keep").iterdir())
    assert size < 1_000_000
    policy = load_policy("default")
    assert policy.meta["algo"] == "ppo-exp" and policy.meta["task"] == "keep"
    assert policy.act(np.zeros((2, policy.obs_dim), np.float32)).shape == (2, 12)


def test_default_policy_keeps_formation_on_held_out_seeds() -> None:
    keep = load_scenario("keep")
    policy = load_policy("default")
    assert policy.meta["residual"] == "slot"
    act, _ = policy_act_fn("default", keep)
    stats = evaluate(act, keep, 200, seed=31_337).stats
    # The shipped bar is 99.5 % success, 0.2 % failures and 2.0 m formation error
    # on 1000 episodes; 200 episodes leave room for sampling noise.
    assert stats["success_rate"] >= 0.985
    assert stats["collision_rate"] + stats["comm_failure_rate"] <= 0.015
    assert stats["formation_error_mean_m"] <= 2.0


def test_default_policy_beats_slot_under_radio_loss() -> None:
    # Where the slot controller fails: a third of setpoints and states lost on every hop
    # (measured here: 56 % against 48 %; at 10 % loss both fly every episode).
    lossy = load_scenario("keep", ["comm.loss_prob=0.3"])
    policy, _ = policy_act_fn("default", lossy)
    slot, _ = controller_act_fn("slot", lossy)
    ours = evaluate(policy, lossy, 200, seed=31_337).stats["success_rate"]
    theirs = evaluate(slot, lossy, 200, seed=31_337).stats["success_rate"]
    assert ours >= theirs + 0.05, (ours, theirs)


def test_shipped_obstacle_policy_is_a_residual_on_the_baseline_and_flies_its_task() -> None:
    obstacle = load_scenario("obstacle")
    policy = load_policy("default", "obstacle")
    assert policy.meta["task"] == "obstacle" and policy.meta["residual"] == "slot"
    act, _ = policy_act_fn("default", obstacle)
    stats = evaluate(act, obstacle, 200, seed=31_337).stats
    assert stats["success_rate"] >= 0.95 and stats["obstacle_hit_rate"] == 0.0
    assert max(stats["collision_rate"], stats["comm_failure_rate"], stats["timeout_rate"]) <= 0.01
