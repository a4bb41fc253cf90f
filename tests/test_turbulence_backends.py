"""The same air on every backend: for one seed the env, both SITL backends and the in-process
JSBSim evaluation fly the same steady wind plus turbulence, and JSBSim adds none of its own."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from leader_brain.learning.core import FormationCore
from swarm_sitl.backends import make_backend
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.scenario import sitl_episode

FT_M = 0.3048
SEED = 31
STEPS = 4
NODE = 4


def _env_winds(core_cls: Any, sc: Any) -> np.ndarray:
    """``(STEPS, 6, 2)`` the winds a one-episode core of ``core_cls`` flies from ``SEED``."""
    class Core(core_cls):  # type: ignore[misc, valid-type]
        def advance(self, action: np.ndarray, eta: np.ndarray) -> np.ndarray:
            self.winds.append(eta[0, :, :2].copy())
            out: np.ndarray = super().advance(action, eta)
            return out

    core = Core(sc, 1, **({"workers": 1} if core_cls is not FormationCore else {}))
    core.winds = []
    try:
        core.reset(seed=SEED)
        for _ in range(STEPS):
            core.step(np.zeros((1, 6, 2)))
    finally:
        core.close()
    return np.asarray(core.winds)


def test_the_env_and_both_sitl_backends_fly_the_same_wind() -> None:
    pytest.importorskip("jsbsim")
    sc = load_scenario("keep", ["noise.turbulence='moderate'", "noise.wind_x_mps=-2"])
    env = _env_winds(FormationCore, sc)
    episode = sitl_episode(sc, SEED)
    kin = make_backend("kinematic", sc, episode, NODE)
    fdm = make_backend("jsbsim", sc, episode, NODE)
    for k in range(STEPS):
        kin.draw()
        fdm.draw()
        assert np.array_equal(kin._eta[0, 0, :2], env[k, NODE])
        written = [fdm.fdm["atmosphere/wind-east-fps"] * FT_M,
                   fdm.fdm["atmosphere/wind-north-fps"] * FT_M]
        np.testing.assert_allclose(written, env[k, NODE], atol=1e-9)
        fdm.advance((0.0, 0.0), fdm.params)
        # What the airframe flew in: JSBSim's total wind is ours, its own turbulence adds none.
        total = [fdm.fdm["atmosphere/total-wind-east-fps"] * FT_M,
                 fdm.fdm["atmosphere/total-wind-north-fps"] * FT_M,
                 fdm.fdm["atmosphere/total-wind-down-fps"] * FT_M]
        np.testing.assert_allclose(total, [*env[k, NODE], 0.0], atol=1e-9)
    # The field is turbulent: the wind changed between steps.
    assert np.ptp(env[:, NODE, 0]) > 0.0


def test_the_in_process_jsbsim_evaluation_flies_the_envs_wind() -> None:
    pytest.importorskip("jsbsim")
    from leader_brain.learning.jsbsim_core import JsbsimCore

    sc = load_scenario("keep", ["noise.turbulence='light'", "noise.wind_y_mps=3"])
    np.testing.assert_array_equal(_env_winds(JsbsimCore, sc), _env_winds(FormationCore, sc))
