"""The one-pass PPO update: one Adam and one clip over every network give each network what
its own loss, its own clip and its own Adam would have."""

from __future__ import annotations

import pytest
import torch

from leader_brain.learning.optim import GroupedClip, make_adam


def _nets(seed: int) -> list[torch.nn.Module]:
    torch.manual_seed(seed)
    return [torch.nn.Sequential(torch.nn.Linear(5, 8), torch.nn.Tanh(), torch.nn.Linear(8, 1))
            for _ in range(3)]


def _losses(nets: list[torch.nn.Module], x: torch.Tensor) -> list[torch.Tensor]:
    # Scales far apart, so a shared global norm would clip the small ones differently.
    return [(k * net(x)).square().mean() for k, net in zip((100.0, 1.0, 0.01), nets,
                                                          strict=True)]


def test_grouped_clip_and_one_adam_equal_one_clip_and_adam_per_network() -> None:
    x = torch.randn(64, 5)
    apart, together = _nets(0), _nets(0)
    opts = [torch.optim.Adam(n.parameters(), lr=1e-2, eps=1e-5) for n in apart]
    one = make_adam([(list(n.parameters()), 1e-2) for n in together])
    clip = GroupedClip([list(n.parameters()) for n in together], 0.5)
    for _ in range(5):
        for net, opt, loss in zip(apart, opts, _losses(apart, x), strict=True):
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 0.5)
            opt.step()
        one.zero_grad()
        sum(_losses(together, x)).backward()
        norms = clip()
        one.step()
        assert norms.shape == (3,)
    for a, b in zip(apart, together, strict=True):
        for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
            torch.testing.assert_close(pa, pb, rtol=1e-5, atol=1e-6)


def test_grouped_clip_scales_each_group_by_its_own_norm() -> None:
    big, small = torch.nn.Parameter(torch.zeros(4)), torch.nn.Parameter(torch.zeros(4))
    big.grad, small.grad = torch.full((4,), 10.0), torch.full((4,), 0.01)
    norms = GroupedClip([[big], [small]], 1.0)()
    torch.testing.assert_close(norms, torch.tensor([20.0, 0.02]))
    torch.testing.assert_close(big.grad.norm(), torch.tensor(1.0), rtol=1e-5, atol=0)
    torch.testing.assert_close(small.grad, torch.full((4,), 0.01))  # under the bound: kept


def test_written_out_log_prob_and_entropy_match_torch_normal() -> None:
    from leader_brain.learning.ppo import gaussian_entropy, gaussian_log_prob

    torch.manual_seed(1)
    mean, log_std = torch.randn(32, 12), torch.randn(12) * 0.5 - 1.0
    action = mean + torch.randn(32, 12)
    dist = torch.distributions.Normal(mean, log_std.exp())
    torch.testing.assert_close(gaussian_log_prob(mean, log_std, action),
                               dist.log_prob(action).sum(-1))
    torch.testing.assert_close(gaussian_entropy(log_std), dist.entropy().sum(-1)[0])


def _agent(algo: str):
    from leader_brain.learning.config import PPOConfig
    from leader_brain.learning.envs import FormationVectorEnv
    from leader_brain.learning.ppo import PPO

    cfg = PPOConfig(algo=algo, num_envs=8, n_steps=16, minibatch_size=64, epochs=1,
                    entropy_coef=0.01, value_clip=0.2)
    agent = PPO(cfg, FormationVectorEnv(num_envs=cfg.num_envs, task="keep"), seed=2)
    agent.collect()
    return agent


def _grads(net: torch.nn.Module) -> list[torch.Tensor]:
    return [p.grad.clone() if p.grad is not None else torch.zeros_like(p)
            for p in net.parameters()]


@pytest.mark.parametrize("algo", ["ppo-exp", "ppo-kl"])
def test_one_backward_over_the_summed_loss_gives_each_network_its_own_loss_gradient(
        algo: str) -> None:
    agent = _agent(algo)
    mb = agent._minibatches()[0]
    owners = {"actor": agent.actor, "value_loss": agent.critic}
    if agent.critic_exp is not None:
        owners["value_exp_loss"] = agent.critic_exp
    agent.opt.zero_grad(set_to_none=True)
    agent.losses(mb).total.backward()
    together = {name: _grads(net) for name, net in owners.items()}
    # Before: one optimizer per network, each differentiating its own loss alone. That is
    # what the sum gives only if no loss reaches another network's parameters.
    for name, net in owners.items():
        agent.opt.zero_grad(set_to_none=True)
        getattr(agent.losses(mb), name).backward()
        for other_name, other in owners.items():
            if other is not net:
                assert all(p.grad is None or not p.grad.any() for p in other.parameters()), (
                    f"{name} reaches the {other_name} network")
        for t, a in zip(together[name], _grads(net), strict=True):
            torch.testing.assert_close(t, a, rtol=1e-6, atol=1e-9)
            assert a.any()  # every parameter learns from its own loss
