"""The env's fast paths give the bits of the slow ones: the view kept through an autoreset,
the noise's per-episode constants kept per env, and swarm bench env's ceiling, radio and
scaling figures come from one run."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

import leader_brain.bench.env as bench_env
from leader_brain.bench.env import format_bench_env, ideal_radio, run_bench_env
from leader_brain.learning import core as core_module
from leader_brain.learning.core import FormationCore
from leader_brain.learning.envs import FormationVectorEnv
from swarm_sitl.model import dynamics
from swarm_sitl.model.config import load_scenario

RADIO = ("comm.loss_prob=0.1", "comm.latency_s=0.1", "comm.jitter_s=0.02")


WINDS = ("noise.wind_x_mps=3", "noise.wind_y_mps=-2", "randomization.wind_max_mps=4",
         "randomization.sigma_xy_min_mps=0.2", "randomization.sigma_xy_max_mps=2")
"""a wind and a turbulence drawn per episode: each new episode has constants of its own"""
ROLLOUT_CASES = {
    "ideal": (),
    "windy": WINDS,
    "lossy_slow": (*RADIO, *WINDS),
    "gilbert_elliott": ("comm.loss_model=gilbert_elliott", "comm.ge_good_loss_prob=0.05",
                        "comm.latency_s=0.05"),
    "float32_lossy": ("model.dtype=float32", *RADIO),
}


def _rollout(overrides: tuple[str, ...], steps: int = 60) -> list[np.ndarray]:
    """Every array a seeded rollout of 24 envs returns, with the core's state and field."""
    env = FormationVectorEnv(num_envs=24, scenario=load_scenario("keep", overrides))
    obs, _ = env.reset(seed=7)
    out = [obs]
    rng = np.random.default_rng(3)
    for _ in range(steps):
        obs, reward, term, trunc, info = env.step(rng.uniform(-0.6, 0.6, (24, 12)))
        out += [obs, reward, term, trunc, info["reward_exp"], info["outcome"],
                info["formation_error_m"], env.core.state.copy(), env.core.gust.copy()]
        if "final_obs" in info:
            out.append(info["final_obs"])
    return out


@pytest.mark.parametrize("case", list(ROLLOUT_CASES))
def test_kept_noise_constants_fly_the_bits_of_drawing_them_every_step(
        case: str, monkeypatch: pytest.MonkeyPatch) -> None:
    fast = _rollout(ROLLOUT_CASES[case])

    def reference(rng: np.random.Generator, noise: dynamics.NoiseParams, gust: np.ndarray,
                  dtype: np.dtype, filt: dynamics.NoiseFilter | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        # the constants derived from the episode's noise parameters at every step, as before
        return dynamics.draw_noise(rng, noise, gust, dtype)

    monkeypatch.setattr(core_module, "draw_noise", reference)
    slow = _rollout(ROLLOUT_CASES[case])
    assert len(fast) == len(slow) > 60 * 9  # episodes ended and restarted along the way
    for a, b in zip(fast, slow, strict=True):
        np.testing.assert_array_equal(a, b)


def test_view_after_a_partial_reset_equals_a_full_recomputation() -> None:
    core = FormationCore(load_scenario("keep", RADIO), 16)
    core.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(12):
        core.view()
        core.step(rng.uniform(-1, 1, (16, 6, 2)) * core.params.action_max)
    core.view()  # cached, as the vector env's final observations leave it
    mask = np.zeros(16, dtype=bool)
    mask[[1, 5, 11]] = True
    core.reset(mask=mask)
    kept = core.view()
    core._view = None
    fresh = core.view()
    for a, b in zip(kept, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.any(kept.age_s[~mask] > 0)  # the kept rows are old views, not all fresh


def test_ideal_radio_drops_loss_and_delay_only() -> None:
    sc = load_scenario("keep", RADIO)
    ideal = ideal_radio(sc)
    assert not ideal.comm.radio.lossy and not ideal.comm.radio.delayed
    assert ideal.comm.d_com_m == sc.comm.d_com_m and ideal.model == sc.model


def test_bench_env_reports_ceiling_radio_and_scaling() -> None:
    args = argparse.Namespace(num_envs=4, steps=3, peer_steps=1, task="keep", scaling=False)
    r = run_bench_env(args, load_scenario("keep", RADIO))
    assert 0 < r["ceiling_ratio"] < 1 and 0 < r["radio_ratio"]
    text = format_bench_env(r)
    assert "dynamics-only ceiling" in text and "this radio / ideal radio" in text
    plain = run_bench_env(args, load_scenario("keep"))
    assert "radio_ratio" not in plain


def test_bench_env_scaling_prints_ours_and_the_ceiling_per_env_count(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_env, "SCALING_ENVS", (1, 4))
    monkeypatch.setattr(bench_env, "SCALING_STEPS", (2, 2))
    args = argparse.Namespace(num_envs=4, steps=2, peer_steps=1, task="keep", scaling=True)
    r = run_bench_env(args, load_scenario("keep"))
    assert list(r["scaling"]) == ["1", "4"]
    for point in r["scaling"].values():
        ours, top = point["env_steps_per_s"], point["ceiling_env_steps_per_s"]
        assert 0 < ours and 0 < top and point["ceiling_ratio"] == pytest.approx(ours / top)
    lines = format_bench_env(r).splitlines()
    assert any("ceiling" in line and "share" in line for line in lines)
    assert sum(line.split()[0] in ("1", "4") and line.endswith("%") for line in lines) == 2
