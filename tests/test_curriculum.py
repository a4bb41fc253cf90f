"""The disturbance curriculum: its schedule, the calmer air it flies, resume, bad values."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from leader_brain.cli import main
from leader_brain.learning.envs import FormationVectorEnv
from leader_brain.learning.envs.mixture import MixtureVectorEnv
from leader_brain.learning.ppo import PPO, PPOConfig
from swarm_sitl.model.config import load_scenario

SMALL = {"num_envs": 8, "n_steps": 32, "epochs": 2, "minibatch_size": 128}  # 256 per rollout


def test_schedule_ramps_linearly_per_update_then_holds() -> None:
    cfg = PPOConfig(**SMALL, curriculum_start=0.2, curriculum_steps=1024)
    got = [cfg.disturbance_fraction(u) for u in range(7)]
    assert got == pytest.approx([0.2, 0.4, 0.6, 0.8, 1.0, 1.0, 1.0])
    assert [PPOConfig(**SMALL).disturbance_fraction(u) for u in (0, 3, 100)] == [1.0] * 3


def test_ppo_collects_each_rollout_in_the_schedules_air() -> None:
    cfg = PPOConfig(**SMALL, curriculum_start=0.0, curriculum_steps=512)
    agent = PPO(cfg, FormationVectorEnv(num_envs=8, task="keep"), seed=1)
    seen = []
    for _ in range(3):
        agent.collect()
        seen.append(agent.env.core.disturbance_scale)
        agent.update()
    assert seen == pytest.approx([0.0, 0.5, 1.0])


def _zero_action_states(env: FormationVectorEnv | MixtureVectorEnv, steps: int) -> np.ndarray:
    env.reset(seed=11)
    cores = [env.core] if isinstance(env, FormationVectorEnv) else [p.core for p in env.parts]
    out = []
    for _ in range(steps):
        env.step(np.zeros((env.num_envs, 12)))
        out.append(np.concatenate([c.state for c in cores]))
    return np.stack(out)


def _air(scale: float, wind: float = 0.0) -> list[str]:
    return [f"disturbance.sigma_uv_mps={scale}", f"disturbance.sigma_psi_radps={0.02 * scale}",
            f"disturbance.sigma_phi_radps={0.02 * scale}", f"disturbance.wind_x_mps={wind}",
            "randomization.enabled=false"]


@pytest.mark.parametrize("scale", [0.0, 0.5])
def test_scaled_air_is_the_scenario_with_scaled_intensities(scale: float) -> None:
    # The steady wind is kept; the turbulence and white noise shrink as their intensities
    # would (the gust field is linear in its intensity, so only rounding separates them).
    calmed = FormationVectorEnv(num_envs=4, overrides=_air(1.0, wind=2.0))
    calmed.set_disturbance_scale(scale)
    scenario = FormationVectorEnv(num_envs=4, overrides=_air(scale, wind=2.0))
    a, b = _zero_action_states(calmed, 30), _zero_action_states(scenario, 30)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    full = _zero_action_states(FormationVectorEnv(num_envs=4, overrides=_air(1.0, 2.0)), 30)
    assert np.abs(full - a).max() > 0.1  # the full air flies another flight


def test_mixture_scales_every_share() -> None:
    sc = load_scenario("keep", _air(1.0))
    mix = MixtureVectorEnv(4, sc, [[], ["comm.d_com_m=40"]])
    mix.set_disturbance_scale(0.0)
    calm = MixtureVectorEnv(4, load_scenario("keep", _air(0.0)), [[], ["comm.d_com_m=40"]])
    np.testing.assert_allclose(_zero_action_states(mix, 20), _zero_action_states(calm, 20),
                               rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="disturbance scale must be in"):
        mix.set_disturbance_scale(1.5)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--curriculum-start", "1.5", "--curriculum-steps", "100"],
         "curriculum_start: must be in [0, 1]"),
        (["--curriculum-start", "0.3"], "curriculum_steps: must be > 0 when curriculum_start"),
        (["--curriculum-steps", "-5"], "curriculum_steps: must be >= 0"),
        (["--algo", "ippo", "--curriculum-start", "0", "--curriculum-steps", "100"],
         "not supported by ippo"),
    ],
)
def test_bad_curriculum_is_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture,
                                          argv: list[str], message: str) -> None:
    assert main(["train", "--out", str(tmp_path / "r"), "--steps", "10", "--no-progress",
                 *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1
