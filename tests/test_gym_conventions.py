"""Gymnasium 1.x conventions: autoreset modes, ``_key`` masks, final_info, seed lists,
reset_mask, and Gymnasium's own wrappers and checks run unchanged on the envs."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import vector as vw

from leader_brain.learning.envs import FormationEnv, FormationVectorEnv
from leader_brain.learning.envs.mixture import MixtureVectorEnv
from swarm_sitl.model.config import load_scenario

KEEP = "swarm/FormationKeeping-v0"
ZERO = np.zeros((4, 12), dtype=np.float32)


# Building an env costs about a second on a loaded machine (the protocol tables), so the
# tests share a few; every test starts with a full reset, which restores all their state.
@pytest.fixture(scope="module")
def vecs() -> dict[AutoresetMode, FormationVectorEnv]:
    """Four sub-envs with episodes of 4 steps, one env per autoreset mode."""
    return {mode: FormationVectorEnv(num_envs=4, overrides=["max_steps=4"], autoreset_mode=mode)
            for mode in AutoresetMode}


@pytest.fixture(scope="module")
def vec3() -> FormationVectorEnv:
    """Three sub-envs of the keep task, built with the class defaults."""
    return FormationVectorEnv(num_envs=3)


@pytest.fixture(scope="module")
def single() -> FormationEnv:
    return FormationEnv()


def _half_finish(env: gym.vector.VectorEnv) -> tuple:
    """Four sub-envs, episodes of 4 steps: sub-envs 0 and 1 restart after two steps, so at
    the fourth step only 2 and 3 end. Returns that step's results."""
    env.reset(seed=3)
    for _ in range(2):
        env.step(ZERO)
    env.reset(options={"reset_mask": np.array([True, True, False, False])})
    env.step(ZERO)
    return env.step(ZERO)


def test_make_vec_defaults_to_next_step_and_gymnasium_sees_no_problem() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # make_vec warns on missing or untyped autoreset_mode
        env = gym.make_vec(KEEP, num_envs=2, vectorization_mode="vector_entry_point")
    assert isinstance(env, FormationVectorEnv)
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP


def test_autoreset_mode_is_chosen_and_declared_per_instance(
        vecs: dict[AutoresetMode, FormationVectorEnv], vec3: FormationVectorEnv) -> None:
    env = gym.make_vec(KEEP, num_envs=2, vectorization_mode="vector_entry_point",
                       autoreset_mode="SameStep")
    assert env.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP
    for mode, vec in vecs.items():
        assert vec.metadata["autoreset_mode"] is mode and vec.autoreset_mode is mode
    assert vec3.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP  # the trainers' default
    assert FormationVectorEnv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP


def test_an_unknown_autoreset_mode_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="autoreset_mode: unknown 'next'"):
        FormationVectorEnv(num_envs=1, autoreset_mode="next")


def test_next_step_returns_the_terminal_obs_then_resets_with_reward_zero(
        vecs: dict[AutoresetMode, FormationVectorEnv]) -> None:
    same, nxt = vecs[AutoresetMode.SAME_STEP], vecs[AutoresetMode.NEXT_STEP]
    same.reset(seed=5)
    nxt.reset(seed=5)
    for _ in range(4):
        _, r_s, _, tr_s, info_s = same.step(ZERO)
        obs_n, r_n, _, tr_n, info_n = nxt.step(ZERO)
    assert tr_s.all() and tr_n.all() and np.array_equal(r_s, r_n)
    assert np.array_equal(obs_n, info_s["final_obs"])  # NEXT_STEP returns the terminal obs
    assert "final_obs" not in info_n and info_n["_episode_return"].all()
    assert np.array_equal(info_n["episode_return"], info_s["episode_return"])
    assert (nxt.core.steps == 4).all()  # not reset yet
    obs, reward, term, trunc, info = nxt.step(np.ones((4, 12), dtype=np.float32))
    assert (nxt.core.steps == 0).all() and not (term | trunc).any()
    assert (reward == 0).all() and (info["reward_exp"] == 0).all()
    assert not info["_reward_exp"].any() and "episode_return" not in info
    assert np.array_equal(obs, nxt.current_obs())
    _, reward, *_ = nxt.step(ZERO)
    assert (reward != 0).all()  # a normal step of the new episode


def test_disabled_refuses_to_step_an_ended_env_until_reset_by_mask(
        vecs: dict[AutoresetMode, FormationVectorEnv]) -> None:
    env = vecs[AutoresetMode.DISABLED]
    env.reset(seed=0)
    for _ in range(4):
        *_, trunc, _ = env.step(ZERO)
    assert trunc.all() and (env.core.steps == 4).all()
    with pytest.raises(ValueError, match=r"sub-envs \[0, 1, 2, 3\] have ended.*reset_mask"):
        env.step(ZERO)
    env.reset(options={"reset_mask": np.array([True, True, True, True])})
    env.step(ZERO)


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
def test_every_info_key_has_its_mask_and_episode_keys_only_where_episodes_ended(
        vecs: dict[AutoresetMode, FormationVectorEnv], mode: AutoresetMode) -> None:
    _, _, term, trunc, info = _half_finish(vecs[mode])
    ended = np.array([False, False, True, True])
    assert np.array_equal(term | trunc, ended)
    for key in (k for k in info if not k.startswith("_")):
        assert f"_{key}" in info, key
    for key in ("episode_return", "episode_length", "episode_formation_error_m",
                "episode_transmissions"):
        assert np.array_equal(info[f"_{key}"], ended), key
    assert info["episode_length"].tolist() == [0, 0, 4, 4]
    assert info["_reward_exp"].all() and info["_outcome"].all()


def test_same_step_gives_final_obs_and_final_info_of_the_finished_envs_only(
        vecs: dict[AutoresetMode, FormationVectorEnv]) -> None:
    _, _, _, _, info = _half_finish(vecs[AutoresetMode.SAME_STEP])
    ended = [False, False, True, True]
    assert info["_final_obs"].tolist() == ended and info["_final_info"].tolist() == ended
    final = info["final_info"]
    for key in ("reward_exp", "outcome", "formation_error_m", "transmissions"):
        assert final[f"_{key}"].tolist() == ended
        assert np.array_equal(final[key][2:], info[key][2:])
    assert not info["final_obs"][:2].any()


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
def test_dict_info_to_list_hands_episode_values_only_to_envs_that_finished(
        vecs: dict[AutoresetMode, FormationVectorEnv], mode: AutoresetMode) -> None:
    _, _, _, _, infos = _half_finish(vw.DictInfoToList(vecs[mode]))
    assert isinstance(infos, list) and len(infos) == 4
    for i in (0, 1):
        assert "episode_return" not in infos[i] and "final_info" not in infos[i]
        assert "reward_exp" in infos[i]
    for i in (2, 3):
        assert infos[i]["episode_length"] == 4
        assert ("final_info" in infos[i]) == (mode is AutoresetMode.SAME_STEP)
    if mode is AutoresetMode.SAME_STEP:
        assert infos[2]["final_info"]["outcome"] == infos[2]["outcome"]
        assert infos[2]["final_obs"].shape == (59,)


def test_a_list_of_seeds_gives_each_env_the_single_envs_start(
        vec3: FormationVectorEnv, single: FormationEnv) -> None:
    obs, _ = vec3.reset(seed=[5, 9, None])
    for i, s in enumerate((5, 9)):
        o, _ = single.reset(seed=s)
        assert np.array_equal(obs[i], o)
        assert np.array_equal(vec3.core.state[i], single.core.state[0])
    runs = []
    for _ in range(2):  # the same list, the same batch (noise included)
        vec3.reset(seed=[5, 9, 11])
        for _ in range(3):
            out = vec3.step(np.full((3, 12), 0.2, dtype=np.float32))
        runs.append(out)
    assert data_equivalence(runs[0], runs[1], exact=True)
    vec3.reset(seed=[5, 9, 12])
    for _ in range(3):
        out = vec3.step(np.full((3, 12), 0.2, dtype=np.float32))
    assert not np.array_equal(out[0][2], runs[0][0][2])


@pytest.mark.parametrize(("seed", "message"), [
    ([1, 2], r"one per sub-env \(num_envs=3\), got 2: \[1, 2\]"),
    ([1, 2, -3], r"int >= 0 or None, got -3"),
    ([1, "x", 3], r"got 'x'"),
    (-1, "must be >= 0, got -1"),
])
def test_a_wrong_seed_is_refused_naming_it(vec3: FormationVectorEnv, seed: object,
                                           message: str) -> None:
    with pytest.raises(ValueError, match=message):
        vec3.reset(seed=seed)  # type: ignore[arg-type]


@pytest.mark.parametrize(("mask", "error", "message"), [
    ([True, False, True], TypeError, "must be a numpy array, got list"),
    (np.array([True, False]), ValueError, r"shape \(3,\), got \(2,\)"),
    (np.array([1, 0, 1]), TypeError, "dtype bool"),
    (np.zeros(3, dtype=bool), ValueError, "at least one True"),
])
def test_a_wrong_reset_mask_is_refused(vec3: FormationVectorEnv, mask: object, error: type,
                                       message: str) -> None:
    with pytest.raises(error, match=message):
        vec3.reset(options={"reset_mask": mask})


def test_reset_mask_resets_only_the_masked_envs(vec3: FormationVectorEnv,
                                               single: FormationEnv) -> None:
    env = vec3
    env.reset(seed=1)
    env.step(np.zeros((3, 12), dtype=np.float32))
    before = env.core.state.copy()
    env.reset(seed=[None, 7, None], options={"reset_mask": np.array([False, True, False])})
    assert np.array_equal(env.core.state[[0, 2]], before[[0, 2]])
    assert env.core.steps.tolist() == [1, 0, 1]
    single.reset(seed=7)
    assert np.array_equal(env.core.state[1], single.core.state[0])


def test_each_standard_wrapper_stacked_on_the_vector_env() -> None:
    base = gym.make_vec(KEEP, num_envs=4, vectorization_mode="vector_entry_point",
                        overrides=["max_steps=4"])
    env = vw.DictInfoToList(vw.RecordEpisodeStatistics(
        vw.DtypeObservation(vw.NormalizeObservation(base), np.float64)))
    obs, infos = env.reset(seed=[0, 1, 2, 3])
    assert obs.dtype == np.float64 and obs.shape == (4, 59) and len(infos) == 4
    for _ in range(3):
        obs, _, _, _, infos = env.step(ZERO)
    assert abs(obs.mean()) < 1.0  # normalized by Gymnasium's running statistics
    _, _, _, trunc, infos = env.step(ZERO)
    assert trunc.all()
    for info in infos:  # Gymnasium's own episode accounting agrees with the env's
        assert info["episode"]["l"] == info["episode_length"] == 4
        assert info["episode"]["r"] == pytest.approx(info["episode_return"])
    _, reward, *_ = env.step(ZERO)  # the NEXT_STEP reset step
    assert (reward == 0).all()


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
def test_record_episode_statistics_agrees_with_the_env_in_both_modes(
        vecs: dict[AutoresetMode, FormationVectorEnv], mode: AutoresetMode) -> None:
    env = vw.RecordEpisodeStatistics(vecs[mode])
    _, _, _, _, info = _half_finish(env)
    assert info["_episode"].tolist() == [False, False, True, True]
    assert np.allclose(info["episode"]["r"][2:], info["episode_return"][2:])
    assert info["episode"]["l"][2:].tolist() == [4, 4]


def test_the_single_env_passes_check_env_with_render_and_takes_the_wrappers() -> None:
    env = gym.make(KEEP, render_mode="rgb_array", overrides=["max_steps=3"])
    check_env(env.unwrapped)  # with the render check
    wrapped = gym.wrappers.DtypeObservation(
        gym.wrappers.NormalizeObservation(gym.wrappers.RecordEpisodeStatistics(env)), np.float64)
    obs, _ = wrapped.reset(seed=0)
    assert obs.dtype == np.float64
    for _ in range(3):
        obs, _, _, trunc, info = wrapped.step(np.zeros(12, dtype=np.float32))
    assert trunc and info["episode"]["l"] == 3


def test_the_mixture_env_takes_the_modes_seed_lists_and_masks() -> None:
    env = MixtureVectorEnv(4, load_scenario("keep", ["max_steps=4"]),
                           [(), ("comm.d_com_m=12.0",)], autoreset_mode="NextStep")
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    vw.NormalizeObservation(env)  # accepted
    obs, _ = env.reset(seed=[4, 5, 6, 7])
    assert np.array_equal(obs[3], FormationEnv(
        scenario=env.parts[1].scenario).reset(seed=7)[0])
    same = MixtureVectorEnv(4, load_scenario("keep", ["max_steps=4"]),
                            [(), ("comm.d_com_m=12.0",)])
    _, _, _, _, info = _half_finish(same)
    assert info["_final_info"].tolist() == [False, False, True, True]
    assert info["final_info"]["_outcome"].tolist() == [False, False, True, True]
    assert info["_episode_return"].tolist() == [False, False, True, True]


def test_the_trainers_refuse_an_env_that_does_not_autoreset_in_the_same_step(
        vecs: dict[AutoresetMode, FormationVectorEnv]) -> None:
    from leader_brain.learning.config import PPOConfig
    from leader_brain.learning.ppo import PPO  # torch: the train extra

    with pytest.raises(ValueError, match="PPO needs a vector env with autoreset_mode SAME_STEP, "
                                         "got NEXT_STEP"):
        PPO(PPOConfig(num_envs=4, n_steps=16, minibatch_size=64), vecs[AutoresetMode.NEXT_STEP], 0)
