"""The shipped pilots (keep: the demo's; obstacle) reach the target in SITL on at least 9 of
10 seeds."""

from __future__ import annotations

import pytest

from leader_brain.sitl.flight import FlightSpec, default_pilot, fly
from swarm_sitl.model.config import load_scenario


@pytest.mark.slow
@pytest.mark.parametrize("task", ["keep", "obstacle"])
def test_default_pilot_reaches_target_without_collision_or_disconnection(tmp_path,
                                                                         task: str) -> None:
    policy, controller = default_pilot(None, None, task)
    assert policy is not None  # both tasks ship a policy
    good, outcomes = 0, []
    for seed in range(10):
        flight = fly(FlightSpec(scenario=load_scenario(task), seed=seed, policy=policy,
                                controller=controller, gcs_url="udpout:127.0.0.1:9",
                                log_dir=tmp_path / f"seed{seed}"))
        assert flight.result.ok, flight.result.message
        s = flight.summary
        outcomes.append(s["outcome"])
        good += s["reached_target"] and s["collisions"] == 0 and s["comm_failures"] == 0
    assert good >= 9, outcomes
