"""The PPO core: GAE, PPO-Exp's epsilon rule, variant equivalence and learning progress."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from leader_brain.learning.envs import FormationVectorEnv
from leader_brain.learning.ppo import PPO, PPOConfig, adapt_eps, compute_gae

SMALL = {"num_envs": 8, "n_steps": 32, "epochs": 2, "minibatch_size": 128}


def test_gae_matches_hand_computed_case() -> None:
    # gamma 0.9, lambda 0.8; the episode ends after t=1, so t=1 does not bootstrap.
    rewards = torch.tensor([[1.0], [2.0], [3.0]])
    values = torch.tensor([[0.5], [1.0], [1.5]])
    dones = torch.tensor([[0.0], [1.0], [0.0]])
    adv, ret = compute_gae(rewards, values, dones, torch.tensor([2.0]), 0.9, 0.8)
    # t=2: 3 + 0.9*2 - 1.5 = 3.3; t=1: 2 - 1 = 1; t=0: (1 + 0.9*1 - 0.5) + 0.72*1 = 2.12
    assert adv[:, 0].tolist() == pytest.approx([2.12, 1.0, 3.3])
    assert ret[:, 0].tolist() == pytest.approx([2.62, 2.0, 4.8])


@pytest.mark.parametrize(
    ("s_prev", "s_now", "expected"),
    [
        (None, -5.0, 0.1),      # first rollout: no previous statistic
        (-10.0, -10.0, 0.1),    # unchanged statistic
        (-10.0, -9.8, 0.08),    # rise by 2 %: tighten by 0.02
        (-10.0, -10.2, 0.12),   # fall by 2 %: loosen by 0.02
        (1.0, 5.0, 0.05),       # rise of 400 %: the step is clipped to eps/2
        (1.0, -3.0, 0.15),      # fall of 400 %: clipped to eps/2 the other way
    ],
)
def test_eps_rule_branches(s_prev: float | None, s_now: float, expected: float) -> None:
    assert adapt_eps(0.1, s_prev, s_now, 0.01, 0.5) == pytest.approx(expected)


def test_eps_rule_clamps_to_range() -> None:
    assert adapt_eps(0.1, 1.0, 5.0, 0.07, 0.5) == pytest.approx(0.07)
    assert adapt_eps(0.1, 1.0, -3.0, 0.01, 0.13) == pytest.approx(0.13)


def test_eps_rule_zero_guard() -> None:
    # A previous mean of exactly zero must not divide by zero; the step is the clipped max.
    up = adapt_eps(0.1, 0.0, 1e-3, 0.01, 0.5)
    down = adapt_eps(0.1, 0.0, -1e-3, 0.01, 0.5)
    assert np.isfinite(up) and np.isfinite(down)
    assert up == pytest.approx(0.05) and down == pytest.approx(0.15)


def _agent(algo: str, seed: int = 3, **kw: object) -> PPO:
    cfg = PPOConfig(algo=algo, **{**SMALL, **kw})
    return PPO(cfg, FormationVectorEnv(num_envs=cfg.num_envs, task="keep"), seed)


def test_ppo_exp_without_adaptation_equals_ppo_clip() -> None:
    exp, clip = _agent("ppo-exp", eps_adapt=False), _agent("ppo-clip")
    for agent in (exp, clip):
        agent.collect()
        agent.update()
    assert exp.eps == clip.eps == 0.1
    for (name, a), (_, b) in zip(exp.actor.state_dict().items(),
                                 clip.actor.state_dict().items(), strict=True):
        assert torch.equal(a, b), name
    for (name, a), (_, b) in zip(exp.critic.state_dict().items(),
                                 clip.critic.state_dict().items(), strict=True):
        assert torch.equal(a, b), name


def test_ppo_exp_adapts_eps_and_ppo_kl_adapts_beta() -> None:
    exp, kl = _agent("ppo-exp"), _agent("ppo-kl", target_kl=1e-6)
    for _ in range(2):
        exp.collect()
        exp.update()
        kl.collect()
        kl.update()
    assert exp.eps != 0.1  # two statistics seen: the rule moved epsilon
    assert kl.kl_beta > 1.0  # measured KL far above the tiny target: penalty doubled


@pytest.mark.slow
def test_short_fixed_seed_run_improves_keep_return() -> None:
    # The measure is the return of the policy PPO optimizes (the stochastic one) on the
    # episodes of its rollouts; early on the deterministic mean is no better than no control.
    torch.set_num_threads(1)
    agent = _agent("ppo-clip", seed=0, num_envs=32, n_steps=64, epochs=10, minibatch_size=512,
                   lr_actor=1e-3, log_std_init=-1.0)
    returns, lengths = [], []
    for _ in range(40):
        stats = agent.collect()
        agent.update()
        returns.append(stats.return_mean)
        lengths.append(agent.cfg.rollout_size / stats.episodes)
    assert np.mean(returns[-3:]) > np.mean(returns[:3]) + 0.1
    assert np.mean(lengths[-3:]) > 1.3 * np.mean(lengths[:3])
