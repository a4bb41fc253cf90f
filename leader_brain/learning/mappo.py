"""Six learning UAVs on the project's PPO core: ``ppo-exp-dec`` and ``ippo``.

The variant of :mod:`leader_brain.learning.ppo` for the decentralized rows, on
:class:`~leader_brain.learning.multiagent.MultiAgentBatch`. It reuses that module's pieces
unchanged: :func:`~leader_brain.learning.ppo.compute_gae`, PPO-Exp's
:func:`~leader_brain.learning.ppo.adapt_eps`, the clipped surrogate, the second critic on the
exploration reward and :class:`~leader_brain.learning.ppo.RolloutStats`/``UpdateStats``.
What differs, after MAPPO (Yu et al. 2022; marlbenchmark/on-policy is the algorithmic
reference, none of its code is used):

* every UAV has an actor on its own local observation: one shared actor told apart by the
  agent id in the observation (``shared_actor``, the default), or six separate actors;
* ``ppo-exp-dec``: both critics see the global state (MAPPO's centralized V,
  ``onpolicy/algorithms/r_mappo/algorithm/r_actor_critic.py``); ``ippo``: each agent's
  critics see its own observation (independent PPO with shared parameters, the CleanRL
  PettingZoo pattern, ``docs/tutorials/cleanrl/implementing_PPO.md`` in PettingZoo);
* value normalization (``value_norm``): the critics learn returns standardized by running
  statistics, debiased exponential moments as ``onpolicy/utils/valuenorm.py`` keeps them;
* GAE per agent: every agent's advantages come from the team reward and its own value
  sequence (``onpolicy/utils/shared_buffer.py``, ``compute_returns`` per agent column);
* epsilon adapts after each rollout from the batch mean of the exploration advantage over
  all agents, by PPO-Exp's rule.

One env step is one decision of the whole formation (six actions), the unit the centralized
rows count, so budgets compare.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
from typing import Any

import numpy as np
import torch
from torch import nn

from follower_firmware.local_observation import LOCAL_OBS_DIM
from follower_firmware.swarm import NUM_UAVS
from leader_brain.learning.config import PPOConfig
from leader_brain.learning.multiagent import AGENT_ACT_DIM, STATE_DIM, MultiAgentBatch
from leader_brain.learning.networks import RunningNorm, mlp
from leader_brain.learning.ppo import RolloutStats, UpdateStats, adapt_eps, compute_gae
from swarm_sitl.model.outcome import OUTCOME_NAMES, Outcome


class ValueNorm(nn.Module):
    """Running mean and variance of value targets, as debiased exponential moments."""

    # the registered buffers, declared for the type checker (Module.__getattr__ is untyped)
    m1: torch.Tensor
    m2: torch.Tensor
    weight: torch.Tensor

    def __init__(self, beta: float = 0.99999) -> None:
        super().__init__()
        self.beta = beta
        self.register_buffer("m1", torch.zeros((), dtype=torch.float64))
        self.register_buffer("m2", torch.zeros((), dtype=torch.float64))
        self.register_buffer("weight", torch.zeros((), dtype=torch.float64))

    def update(self, x: torch.Tensor) -> None:
        """Fold a batch of raw targets into the moments."""
        x = x.double()
        self.m1.mul_(self.beta).add_((1 - self.beta) * x.mean())
        self.m2.mul_(self.beta).add_((1 - self.beta) * x.square().mean())
        self.weight.mul_(self.beta).add_(1 - self.beta)

    def stats(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, std); (0, 1) before any update."""
        if float(self.weight) <= 0:
            return torch.zeros(()), torch.ones(())
        mean = self.m1 / self.weight
        var = (self.m2 / self.weight - mean.square()).clamp(min=1e-2)
        return mean.float(), var.sqrt().float()

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """Raw to normalized."""
        mean, std = self.stats()
        return (x - mean) / std

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        """Normalized to raw."""
        mean, std = self.stats()
        return x * std + mean


class DecActor(nn.Module):
    """Gaussian actors of the six UAVs on their local observations ``(B, 6, LOCAL_OBS_DIM)``."""

    def __init__(self, shared: bool, hidden: tuple[int, ...], log_std_init: float) -> None:
        super().__init__()
        self.shared = shared
        self.norm = RunningNorm(LOCAL_OBS_DIM)
        count = 1 if shared else NUM_UAVS
        bodies = [mlp([LOCAL_OBS_DIM, *hidden, AGENT_ACT_DIM]) for _ in range(count)]
        for body in bodies:
            last = [m for m in body if isinstance(m, nn.Linear)][-1]
            nn.init.orthogonal_(last.weight, gain=0.01)
        self.bodies = nn.ModuleList(bodies)
        self.log_std = nn.Parameter(torch.full((count, AGENT_ACT_DIM), float(log_std_init)))

    def mean(self, obs: torch.Tensor) -> torch.Tensor:
        """Mean normalized actions ``(B, 6, 2)`` for raw observations."""
        z = self.norm(obs)
        if self.shared:
            out: torch.Tensor = self.bodies[0](z)
            return out
        return torch.stack([body(z[:, i]) for i, body in enumerate(self.bodies)], dim=1)

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        """Independent Gaussians per agent and component."""
        return torch.distributions.Normal(self.mean(obs), self.log_std.exp())

    @torch.no_grad()
    def act_deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """The deployed actions: the means clipped to [-1, 1]."""
        return self.mean(obs).clamp(-1.0, 1.0)


class MACritics(nn.Module):
    """V and V_exp: on the global state (centralized) or on each agent's observation."""

    def __init__(self, central: bool, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.central = central
        dim = STATE_DIM if central else LOCAL_OBS_DIM
        self.state_norm = RunningNorm(STATE_DIM)
        self.v = mlp([dim, *hidden, 1])
        self.v_exp = mlp([dim, *hidden, 1])

    def forward(self, z_obs: torch.Tensor,
                state: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(V, V_exp), each ``(B, 6)``, from normalized observations and raw states."""
        if self.central:
            z = self.state_norm(state)
            n = z.shape[0]
            return (self.v(z).expand(n, NUM_UAVS), self.v_exp(z).expand(n, NUM_UAVS))
        return self.v(z_obs).squeeze(-1), self.v_exp(z_obs).squeeze(-1)


class MultiAgentPPO:
    """The PPO-Exp learner for six UAV actors; its state is checkpointable like ``PPO``'s."""

    def __init__(self, cfg: PPOConfig, env: MultiAgentBatch, seed: int) -> None:
        if env.num_envs != cfg.num_envs:
            raise ValueError(f"env has {env.num_envs} envs, config {cfg.num_envs}")
        flies = (env.residual, env.residual_scale, env.residual_leader)
        if env.residual != cfg.residual or (cfg.residual and flies != (
                cfg.residual, cfg.residual_scale, cfg.residual_leader)):
            raise ValueError(f"the batch flies residual {flies}, the config trains "
                             f"{(cfg.residual, cfg.residual_scale, cfg.residual_leader)}: build "
                             "the MultiAgentBatch with the config's residual settings")
        self.cfg = cfg
        self.env = env
        torch.manual_seed(seed)
        self.actor = DecActor(cfg.shared_actor, cfg.hidden, cfg.log_std_init)
        self.critics = MACritics(cfg.algo == "ppo-exp-dec", cfg.hidden)
        self.vnorm = ValueNorm()
        self.vnorm_exp = ValueNorm()
        self.opt_actor = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr_actor, eps=1e-5)
        self.opt_critic = torch.optim.Adam(self.critics.parameters(), lr=cfg.lr_critic,
                                           eps=1e-5)
        self.gen = torch.Generator().manual_seed(seed)
        t, n = cfg.n_steps, cfg.num_envs
        self.buf = {"obs": torch.zeros(t, n, NUM_UAVS, LOCAL_OBS_DIM),
                    "state": torch.zeros(t, n, STATE_DIM),
                    "actions": torch.zeros(t, n, NUM_UAVS, AGENT_ACT_DIM),
                    "logp": torch.zeros(t, n, NUM_UAVS), "rewards": torch.zeros(t, n, NUM_UAVS),
                    "rewards_exp": torch.zeros(t, n, NUM_UAVS),
                    "dones": torch.zeros(t, n, NUM_UAVS), "values": torch.zeros(t, n, NUM_UAVS),
                    "values_exp": torch.zeros(t, n, NUM_UAVS)}
        self.adv = self.ret = self.adv_exp = self.ret_exp = torch.zeros(0)
        self.eps = cfg.eps_init
        self.s_prev: float | None = None
        self.kl_beta = cfg.kl_beta_init
        self.updates = 0
        self.env_steps = 0
        obs, state = env.reset(seed=seed)
        self.obs, self.state = obs.astype(np.float32), state.astype(np.float32)
        self.ep_return = np.zeros(cfg.num_envs)

    def _values(self, obs: torch.Tensor, state: torch.Tensor) -> tuple[torch.Tensor,
                                                                       torch.Tensor]:
        """Raw (denormalized) V and V_exp ``(B, 6)``."""
        v, v_exp = self.critics(self.actor.norm(obs), state)
        if self.cfg.value_norm:
            return self.vnorm.denormalize(v), self.vnorm_exp.denormalize(v_exp)
        return v, v_exp

    @torch.no_grad()
    def collect(self) -> RolloutStats:
        """``n_steps`` formation decisions with the stochastic actors into the storage."""
        cfg, buf = self.cfg, self.buf
        returns: list[float] = []
        outcomes: list[int] = []
        form_err: list[float] = []
        for t in range(cfg.n_steps):
            obs_t, state_t = torch.from_numpy(self.obs), torch.from_numpy(self.state)
            dist = self.actor.dist(obs_t)
            action = dist.loc + dist.scale * torch.randn(dist.loc.shape, generator=self.gen)
            v, v_exp = self._values(obs_t, state_t)
            res = self.env.step(action.numpy().astype(np.float64))
            r = res.reward * cfg.reward_scale
            r_exp = res.reward_exp * cfg.reward_scale
            done = res.terminated | res.truncated
            timeout = res.truncated & ~res.terminated
            r_a = np.repeat(r[:, None], NUM_UAVS, axis=1)
            r_exp_a = np.repeat(r_exp[:, None], NUM_UAVS, axis=1)
            if timeout.any():
                # Bootstrap a truncated episode from the values of its final observation.
                fin = np.zeros_like(self.obs)
                fin_s = np.zeros_like(self.state)
                fin[done], fin_s[done] = res.info["final_obs"], res.info["final_state"]
                fv, fv_exp = self._values(torch.from_numpy(fin), torch.from_numpy(fin_s))
                mask = timeout[:, None].astype(np.float64)
                r_a = r_a + cfg.gamma * fv.numpy() * mask
                r_exp_a = r_exp_a + cfg.gamma * fv_exp.numpy() * mask
            buf["obs"][t], buf["state"][t], buf["actions"][t] = obs_t, state_t, action
            buf["logp"][t] = dist.log_prob(action).sum(-1)
            buf["rewards"][t] = torch.from_numpy(r_a).float()
            buf["rewards_exp"][t] = torch.from_numpy(r_exp_a).float()
            buf["dones"][t] = torch.from_numpy(done).float()[:, None]
            buf["values"][t], buf["values_exp"][t] = v, v_exp
            self.ep_return += res.reward
            if done.any():
                idx = np.flatnonzero(done)
                returns += self.ep_return[idx].tolist()
                outcomes += np.asarray(res.info["outcome"])[idx].astype(int).tolist()
                form_err += np.asarray(res.info["formation_error_m"])[idx].tolist()
                self.ep_return[idx] = 0.0
            self.obs, self.state = res.obs.astype(np.float32), res.state.astype(np.float32)
        self.env_steps += cfg.rollout_size
        last_v, last_v_exp = self._values(torch.from_numpy(self.obs),
                                          torch.from_numpy(self.state))
        t_n, a = cfg.n_steps, cfg.num_envs * NUM_UAVS

        def gae(rew: torch.Tensor, val: torch.Tensor,
                last: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            # Each (env, agent) column is its own sequence: GAE per agent.
            adv, ret = compute_gae(rew.reshape(t_n, a), val.reshape(t_n, a),
                                   buf["dones"].reshape(t_n, a), last.reshape(a),
                                   cfg.gamma, cfg.gae_lambda)
            return adv.reshape(val.shape), ret.reshape(val.shape)

        self.adv, self.ret = gae(buf["rewards"], buf["values"], last_v)
        self.adv_exp, self.ret_exp = gae(buf["rewards_exp"], buf["values_exp"], last_v_exp)
        n_ep = len(returns)
        counts = np.bincount(np.asarray(outcomes, dtype=int), minlength=len(OUTCOME_NAMES))
        rates = {name: (counts[i] / n_ep if n_ep else math.nan)
                 for i, name in enumerate(OUTCOME_NAMES) if i != Outcome.RUNNING}
        return RolloutStats(n_ep, float(np.mean(returns)) if n_ep else math.nan, rates,
                            float(np.mean(form_err)) if n_ep else math.nan,
                            float(self.adv_exp.mean()))

    def set_lr_fraction(self, frac: float) -> None:
        """Scale both learning rates to ``frac`` of their configured values."""
        for opt, lr in ((self.opt_actor, self.cfg.lr_actor),
                        (self.opt_critic, self.cfg.lr_critic)):
            for group in opt.param_groups:
                group["lr"] = lr * frac

    def _value_loss(self, pred: torch.Tensor, old: torch.Tensor, ret: torch.Tensor,
                    norm: ValueNorm) -> torch.Tensor:
        """The PPO core's value loss, on normalized targets with ``value_norm``."""
        if self.cfg.value_norm:
            ret, old = norm.normalize(ret), norm.normalize(old)
        loss = (pred - ret).square()
        if self.cfg.value_clip > 0:
            clipped = old + (pred - old).clamp(-self.cfg.value_clip, self.cfg.value_clip)
            loss = torch.maximum(loss, (clipped - ret).square())
        return 0.5 * loss.mean()

    def update(self) -> UpdateStats:
        """PPO epochs over the rollout; epsilon adapts first by PPO-Exp's rule."""
        cfg, buf = self.cfg, self.buf
        if cfg.eps_adapt:
            s_now = float(self.adv_exp.mean())
            self.eps = adapt_eps(self.eps, self.s_prev, s_now, cfg.eps_min, cfg.eps_max)
            self.s_prev = s_now
        if cfg.value_norm:
            self.vnorm.update(self.ret)
            self.vnorm_exp.update(self.ret_exp)
        size = cfg.rollout_size
        flat = {k: v.reshape(size, *v.shape[2:]) for k, v in buf.items()}
        flat.update(adv=self.adv.reshape(size, NUM_UAVS), ret=self.ret.reshape(size, NUM_UAVS),
                    ret_exp=self.ret_exp.reshape(size, NUM_UAVS))
        sums = np.zeros(6)
        n = 0
        n_mb = size // cfg.minibatch_size
        for _ in range(cfg.epochs):
            perm = torch.randperm(size, generator=self.gen)
            for idx in perm[: n_mb * cfg.minibatch_size].reshape(n_mb, -1):
                mb = {k: v[idx] for k, v in flat.items()}
                dist = self.actor.dist(mb["obs"])
                logp = dist.log_prob(mb["actions"]).sum(-1)
                log_ratio = logp - mb["logp"]
                ratio = log_ratio.exp()
                adv = (mb["adv"] - mb["adv"].mean()) / (mb["adv"].std() + 1e-8)
                clipped = ratio.clamp(1 - self.eps, 1 + self.eps)
                pg_loss = -torch.minimum(ratio * adv, clipped * adv).mean()
                entropy = dist.entropy().sum(-1).mean()
                self.opt_actor.zero_grad()
                (pg_loss - cfg.entropy_coef * entropy).backward()
                nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.max_grad_norm)
                self.opt_actor.step()

                v, v_exp = self.critics(self.actor.norm(mb["obs"]), mb["state"])
                v_loss = self._value_loss(v, mb["values"], mb["ret"], self.vnorm)
                ve_loss = self._value_loss(v_exp, mb["values_exp"], mb["ret_exp"],
                                           self.vnorm_exp)
                self.opt_critic.zero_grad()
                (v_loss + ve_loss).backward()
                # Each critic is clipped on its own, as in the PPO core.
                for head in (self.critics.v, self.critics.v_exp):
                    nn.utils.clip_grad_norm_(head.parameters(), cfg.max_grad_norm)
                self.opt_critic.step()
                kl = ((ratio - 1) - log_ratio).mean()
                clip_frac = ((ratio - 1).abs() > self.eps).float().mean()
                sums += [pg_loss.item(), v_loss.item(), ve_loss.item(), entropy.item(),
                         kl.item(), clip_frac.item()]
                n += 1
        means = sums / max(n, 1)
        self.actor.norm.update(buf["obs"].reshape(-1, LOCAL_OBS_DIM).numpy())
        self.critics.state_norm.update(buf["state"].reshape(-1, STATE_DIM).numpy())
        self.updates += 1
        pl, vl, vel, ent, kl, cf = (float(v) for v in means)
        return UpdateStats(pl, vl, vel, ent, kl, cf, eps=self.eps, kl_beta=self.kl_beta)

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue bit-for-bit: weights, optimizers, RNGs, env."""
        return {"config": dataclasses.asdict(self.cfg), "actor": self.actor.state_dict(),
                "critics": self.critics.state_dict(), "vnorm": self.vnorm.state_dict(),
                "vnorm_exp": self.vnorm_exp.state_dict(),
                "opt_actor": self.opt_actor.state_dict(),
                "opt_critic": self.opt_critic.state_dict(), "gen": self.gen.get_state(),
                "eps": self.eps, "s_prev": self.s_prev, "updates": self.updates,
                "env_steps": self.env_steps, "obs": self.obs, "state": self.state,
                "ep_return": self.ep_return, "env": pickle.dumps(self.env)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output (the env is replaced by the saved one)."""
        self.actor.load_state_dict(state["actor"])
        self.critics.load_state_dict(state["critics"])
        self.vnorm.load_state_dict(state["vnorm"])
        self.vnorm_exp.load_state_dict(state["vnorm_exp"])
        self.opt_actor.load_state_dict(state["opt_actor"])
        self.opt_critic.load_state_dict(state["opt_critic"])
        self.gen.set_state(state["gen"])
        self.eps, self.s_prev = state["eps"], state["s_prev"]
        self.updates, self.env_steps = state["updates"], state["env_steps"]
        self.obs, self.state, self.ep_return = state["obs"], state["state"], state["ep_return"]
        self.env = pickle.loads(state["env"])
