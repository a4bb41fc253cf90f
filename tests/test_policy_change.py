"""The shipped change policy: a small residual on the column-merge baseline that flies the
change task in the env and in SITL."""

from __future__ import annotations

import pytest

from leader_brain.commands.eval import policy_act_fn
from leader_brain.learning.evaluate import evaluate
from leader_brain.runtime.policy import load_policy, shipped_policy_dir
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import load_scenario


def test_shipped_change_policy_is_a_small_residual_on_the_baseline_and_flies_its_task() -> None:
    change = load_scenario("change")
    policy = load_policy("default", "change")
    assert policy.meta["task"] == "change" and policy.meta["residual"] == "slot"
    # Corrections within a tenth of the limits: 0.3 broke the column on 2 of 10 SITL seeds.
    assert policy.meta["residual_scale"] <= 0.1
    act, _ = policy_act_fn("default", change)
    stats = evaluate(act, change, 200, seed=31_337).stats
    # The shipped bar (1000 held-out episodes): >= 95 % success, 0 collisions, delta_x <= 10 m.
    assert stats["success_rate"] >= 0.95 and stats["collision_rate"] == 0.0
    assert stats["delta_x_m"] <= 10.0


@pytest.mark.slow
def test_sitl_flies_the_change_task_with_the_shipped_policy_where_0_3_broke_the_chain(
        tmp_path) -> None:
    # Seed 8: there the 0.3 residual flapped a route across d_com and lost the chain.
    spec = FlightSpec(scenario=load_scenario("change"), seed=8,
                      policy=str(shipped_policy_dir("change")),
                      gcs_url="udpout:127.0.0.1:9", log_dir=tmp_path)
    flight = fly(spec)
    assert flight.result.ok, flight.result.message
    assert flight.summary is not None
    assert flight.summary["outcome"] == "success" and flight.summary["collisions"] == 0
