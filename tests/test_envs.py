"""Gymnasium envs: registration, check_env, single/vector equivalence, noise independence."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from leader_brain.learning.envs import ENV_IDS, FormationEnv, FormationVectorEnv
from leader_brain.runtime.observation import OBS_DIM


@pytest.mark.parametrize("env_id", sorted(ENV_IDS.values()))
def test_check_env_passes(env_id: str) -> None:
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)


def test_make_vec_gives_the_native_vector_env() -> None:
    env = gym.make_vec("swarm/FormationKeeping-v0", num_envs=8,
                       vectorization_mode="vector_entry_point")
    assert isinstance(env, FormationVectorEnv)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (8, OBS_DIM) and obs.dtype == np.float32


def test_single_env_and_one_env_vector_env_give_identical_trajectories() -> None:
    single = FormationEnv()
    vec = FormationVectorEnv(num_envs=1)
    o1, _ = single.reset(seed=7)
    o2, _ = vec.reset(seed=7)
    rng = np.random.default_rng(0)
    assert np.array_equal(o1, o2[0])
    for _ in range(60):
        a = rng.uniform(-1, 1, 12).astype(np.float32)
        o1, r1, te1, tr1, info1 = single.step(a)
        o2, r2, te2, tr2, _ = vec.step(a[None])
        assert r1 == r2[0] and te1 == te2[0] and tr1 == tr2[0]
        if te1 or tr1:
            break
        assert np.array_equal(o1, o2[0])
        assert np.array_equal(single.core.state, vec.core.state)


def test_same_seed_same_trajectory() -> None:
    runs = []
    for _ in range(2):
        env = FormationVectorEnv(num_envs=4)
        env.reset(seed=11)
        for _ in range(30):
            env.step(np.full((4, 12), 0.3, dtype=np.float32))
        runs.append(env.core.state.copy())
    assert np.array_equal(runs[0], runs[1])


def test_sub_envs_draw_independent_noise() -> None:
    env = FormationVectorEnv(num_envs=2048, overrides=["randomization.enabled=false"])
    env.reset(seed=3)
    before = env.core.state.copy()
    env.step(np.zeros((2048, 12), dtype=np.float32))
    drift = env.core.state[:, 0, 0] - before[:, 0, 0]  # leader's east drift = noise * dt
    # Identical starts and actions: any spread is noise. Independent N(0, 1) m/s over 0.5 s
    # gives std 0.5 m and no correlation between neighbouring sub-envs.
    assert drift.std() == pytest.approx(0.5, rel=0.05)
    corr = np.corrcoef(drift[:-1], drift[1:])[0, 1]
    assert abs(corr) < 0.1  # 4.5 standard errors at n = 2048
    assert len(np.unique(np.round(drift, 9))) == 2048


def test_nan_action_raises_and_out_of_range_is_clipped() -> None:
    env = FormationVectorEnv(num_envs=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN or infinite"):
        env.step(np.full((2, 12), np.nan, dtype=np.float32))
    a, b = FormationVectorEnv(num_envs=2), FormationVectorEnv(num_envs=2)
    a.reset(seed=1)
    b.reset(seed=1)
    a.step(np.full((2, 12), 5.0, dtype=np.float32))
    b.step(np.ones((2, 12), dtype=np.float32))
    assert np.array_equal(a.core.state, b.core.state)


def test_autoreset_same_step_reports_final_obs_and_episode_stats() -> None:
    env = FormationVectorEnv(num_envs=4, overrides=["max_steps=5"])
    env.reset(seed=0)
    for _ in range(5):
        obs, _, term, trunc, info = env.step(np.zeros((4, 12), dtype=np.float32))
    assert trunc.all() and not term.any()
    assert info["_final_obs"].all()
    assert info["episode_length"].tolist() == [5, 5, 5, 5]
    assert not np.array_equal(info["final_obs"], obs)  # obs is already the next episode's
    assert (env.core.steps == 0).all()


def test_info_carries_outcome_formation_error_and_transmissions() -> None:
    env = FormationEnv()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(12, dtype=np.float32))
    assert info["outcome"] == "running"
    assert 0 <= info["formation_error_m"] < 5
    assert info["transmissions"] == 14

