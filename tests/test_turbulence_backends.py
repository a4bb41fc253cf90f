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


def test_eval_robustness_runs_the_grid_on_jsbsim_with_the_paired_verdict(tmp_path,
                                                                         capsys) -> None:
    pytest.importorskip("jsbsim")
    import json

    from leader_brain.cli import main

    grid = tmp_path / "g.toml"
    grid.write_text('task = "keep"\nepisodes = 2\nseed = 5\n\n[axes]\n'
                    '"noise.turbulence" = ["moderate"]\n')
    args = ["eval", "--robustness", str(grid), "--pilot", "slot", "--pilot", "none",
            "--set", "max_steps=6", "--json"]
    assert main([*args, "--backend", "jsbsim"]) == 0
    fdm = json.loads(capsys.readouterr().out)
    assert main(args) == 0
    kin = json.loads(capsys.readouterr().out)
    assert fdm["backend"] == "jsbsim" and kin["backend"] == "kinematic"
    assert [p["point"] for p in fdm["points"]] == [p["point"] for p in kin["points"]]
    for point in fdm["points"]:
        assert point["slot"]["fdm_diverged"] == 0
        assert len(point["none"]["success_per_episode"]) == 2
    assert set(fdm["against_slot"]) == {"none"}
    # The FDMs flew their own airframes: the formation error is not the kinematic model's.
    assert (fdm["points"][1]["slot"]["formation_error_mean_m"]
            != kin["points"][1]["slot"]["formation_error_mean_m"])
