"""The formation's PettingZoo env passes PettingZoo's own API, seed, cycle and state tests."""

from __future__ import annotations

import numpy as np
from pettingzoo.test import max_cycles_test, parallel_api_test, parallel_seed_test, state_test

from leader_brain.learning.envs import pettingzoo as pz_env
from leader_brain.learning.multiagent import MultiAgentBatch
from swarm_sitl.model.config import load_scenario


def test_parallel_api() -> None:
    parallel_api_test(pz_env.parallel_env(), num_cycles=300)


def test_parallel_seed() -> None:
    parallel_seed_test(pz_env.parallel_env, num_cycles=100)


def test_max_cycles() -> None:
    max_cycles_test(pz_env)


def test_state() -> None:
    state_test(pz_env.env(), pz_env.parallel_env(), num_cycles=20)


def test_same_core_step_as_the_batch() -> None:
    """The PettingZoo env is an adapter: its trajectory is the batch's on the same seed."""
    par = pz_env.parallel_env()
    obs, _ = par.reset(seed=7)
    batch = MultiAgentBatch(load_scenario("keep"), 1, autoreset=False)
    b_obs, b_state = batch.reset(seed=7)
    np.testing.assert_array_equal(obs["uav_5"], b_obs[0, 5])
    rng = np.random.default_rng(0)
    for _ in range(20):
        act = rng.uniform(-0.2, 0.2, (6, 2))
        obs, rew, term, trunc, _ = par.step({f"uav_{i}": act[i] for i in range(6)})
        res = batch.step(act[None])
        np.testing.assert_array_equal(obs["uav_3"], res.obs[0, 3])
        np.testing.assert_array_equal(par.state(), res.state[0])
        assert rew["uav_0"] == res.reward[0]
        assert term["uav_0"] == res.terminated[0] and trunc["uav_0"] == res.truncated[0]
        if not par.agents:
            break


def test_a_follower_out_of_direct_range_ages() -> None:
    """Without relays, a follower the leader cannot reach knows the leader only by hearing;
    with the protocol the leader's table reaches it every step."""
    ages = {}
    for variant in ("protocol", "direct"):
        batch = MultiAgentBatch(load_scenario("keep", [f"comm.variant={variant}"]), 8)
        batch.reset(seed=3)
        for _ in range(4):
            batch.step(np.zeros((8, 6, 2)))
        ages[variant] = batch.known_age_s
    # Followers 2 and 4 start 40 m from the leader (d_com 30 m); follower 2 hears follower
    # 4 only through the leader's table, which under direct never reaches it.
    assert np.all(ages["protocol"][:, 2, 4] == 0.0)
    assert np.all(ages["direct"][:, 2, 4] > 0.0)


def test_own_action_flies_without_the_downlink() -> None:
    """A decentralized UAV flies its own action even where the leader's downlink fails."""
    batch = MultiAgentBatch(load_scenario("keep", ["comm.variant=direct"]), 2)
    batch.reset(seed=5)
    before = batch.core.state[:, 2, 4].copy()
    act = np.zeros((2, 6, 2))
    act[:, 2, 0] = 1.0  # follower 2 (out of the leader's reach) speeds up
    batch.step(act)
    assert not batch.core.downlink[:, 2].any()
    assert np.all(batch.core.state[:, 2, 4] > before + 0.1)


def test_one_vehicle_builds_its_own_row() -> None:
    """A vehicle computing only its own observation gets the row the batch computes."""
    from follower_firmware.local_observation import local_observations

    batch = MultiAgentBatch(load_scenario("keep", ["comm.variant=direct"]), 4)
    batch.reset(seed=9)
    for _ in range(5):
        batch.step(np.random.default_rng(1).uniform(-0.3, 0.3, (4, 6, 2)))
    c = batch.core
    full = batch.observations()
    for i in range(6):
        one = local_observations(batch.known, batch.known_age_s, c.target, c.obstacle,
                                 c.ref_heading, c.mission, agents=np.array([i]))
        np.testing.assert_array_equal(one[:, 0], full[:, i])
