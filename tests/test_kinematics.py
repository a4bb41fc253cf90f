"""The leader's prediction flies the world's model: at the bank limit too, where the roll
rate that pushes further stops (``follower_firmware.kinematics.substep``)."""

from __future__ import annotations

import numpy as np

from leader_brain.bridge import mission_from_scenario
from leader_brain.runtime.view import Limits, predict
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.dynamics import PHI, ModelParams, W, step


def test_prediction_equals_the_world_step_under_a_saturating_roll() -> None:
    sc = load_scenario("keep")
    params = ModelParams.from_config(sc.model)
    lim = Limits.of(mission_from_scenario(sc))
    phi_max, alpha_max = params.limits.phi_max_rad, params.limits.alpha_phi_max_radps2
    # five followers rolling into the bank limit (both sides, from nearer and farther off),
    # the roll acceleration held at its maximum for one decision step
    sign = np.array([1.0, -1.0, 1.0, -1.0, 1.0])
    start = np.zeros((1, 5, 6))
    start[0, :, 2] = 0.3
    start[0, :, PHI] = sign * (phi_max - np.array([0.01, 0.03, 0.05, 0.08, 0.12]))
    start[0, :, 4] = 15.0
    start[0, :, W] = sign * 0.3
    # a setpoint whose roll-rate target is far past the limit: steering toward it asks for
    # alpha_max at every substep; its speed target is the speed held (a_v = 0)
    targets = np.stack([np.full(5, 15.0), sign * 100.0], axis=-1)[None, None]
    predicted = predict(start, np.zeros((1, 5)), np.array([params.dt_s]), targets,
                        np.zeros((1, 1)), lim)

    action = np.stack([np.zeros(5), sign * alpha_max], axis=-1)[None]
    world = step(start, action, np.zeros((1, 5, 4)), params)

    assert np.all(np.abs(world[..., PHI]) == phi_max)  # every one reached the limit
    assert np.all(world[..., W] == 0.0)  # and its roll rate stopped there
    # the prediction's steps end on its clock (a last substep shorter by an ulp or so)
    np.testing.assert_allclose(predicted, world, rtol=0, atol=1e-9)
