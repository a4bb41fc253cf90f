"""Vehicle backends: chosen by name, the kinematic one is the env's model, a bad name fails."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_sitl.backends import BACKENDS, make_backend
from swarm_sitl.config import load_scenario
from swarm_sitl.dynamics import draw_noise, step
from swarm_sitl.scenario import noise_generator, sitl_episode


def test_kinematic_backend_is_the_envs_step_on_its_own_row() -> None:
    sc = load_scenario("keep")
    episode = sitl_episode(sc, 5)
    backend = make_backend("kinematic", sc, episode, 2)
    rng = noise_generator(episode)
    state = episode.setup.state.copy()
    for command in [(1.0, 0.2), (-0.5, -0.4), (0.0, 0.0)]:
        eta = draw_noise(rng, episode.setup.noise, 6)
        act = np.zeros((1, 6, 2))
        act[0, 2] = command
        state = step(state, act, eta, backend.params)
        backend.draw()
        backend.advance(command, backend.params)
        assert np.array_equal(backend.truth, state[0, 2])


def test_unknown_backend_is_refused() -> None:
    sc = load_scenario("keep")
    with pytest.raises(ValueError, match="backend must be one of"):
        make_backend("xplane", sc, sitl_episode(sc, 0), 0)
    assert BACKENDS == ("kinematic", "jsbsim")
