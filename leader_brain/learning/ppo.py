"""The PPO family on the native vector env: ``ppo-clip``, ``ppo-kl`` and ``ppo-exp``.

One core, read top to bottom:

1. :class:`PPOConfig` -- every hyperparameter, with its doc (the CLI's ``--help``).
2. :func:`compute_gae` -- generalized advantage estimation over a ``(T, N)`` rollout.
3. :func:`adapt_eps` -- PPO-Exp's clip rule (docs/design.md, "The algorithm", paper Algorithm 1).
4. :class:`PPO` -- collect a rollout into storage allocated up front, then update:
   the clipped surrogate with the current epsilon (``ppo-clip``, ``ppo-exp``) or the
   surrogate with an adaptive KL penalty (``ppo-kl``). ``ppo-exp`` adds a second critic on
   ``info["reward_exp"]`` and adapts epsilon after each rollout from the batch mean of its
   unnormalized advantage. Value clipping, when enabled, uses its own ``value_clip``.

Timeouts are truncations: their reward is bootstrapped with ``gamma * V(final_obs)``.
"""

from __future__ import annotations

import dataclasses
import math
import pickle
from typing import Any, NamedTuple

import numpy as np
import torch

from leader_brain.learning.config import PPOConfig
from leader_brain.learning.envs.conventions import require_same_step
from leader_brain.learning.envs.mixture import TrainEnv
from leader_brain.learning.networks import ACT_DIM, Critic, GaussianActor
from leader_brain.learning.optim import GroupedClip, make_adam
from leader_brain.runtime.observation import OBS_DIM
from swarm_sitl.model.outcome import OUTCOME_NAMES, Outcome

EPS_TINY = 1e-8
LOG_SQRT_2PI = 0.5 * math.log(2 * math.pi)
STAT_NAMES = ("policy_loss", "value_loss", "value_exp_loss", "entropy", "approx_kl", "clip_frac")
"""what each gradient step adds to the update's statistics (:class:`UpdateStats` order)"""


def gaussian_log_prob(mean: torch.Tensor, log_std: torch.Tensor,
                      action: torch.Tensor) -> torch.Tensor:
    """Log density ``(N,)`` of ``action`` under independent Gaussians ``N(mean, exp(log_std))``.

    The sum over components of ``torch.distributions.Normal.log_prob``, written out so the
    update builds no distribution object per minibatch (and reads ``log std`` directly).
    """
    z = (action - mean) * torch.exp(-log_std)
    return -(0.5 * z.square() + log_std + LOG_SQRT_2PI).sum(-1)


def gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
    """Entropy of the independent Gaussians, summed over components (state-independent)."""
    return (0.5 + LOG_SQRT_2PI + log_std).sum()


def compute_gae(
    rewards: torch.Tensor, values: torch.Tensor, dones: torch.Tensor,
    last_value: torch.Tensor, gamma: float, lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns for a ``(T, N)`` rollout.

    ``dones[t]`` is 1 where the transition at ``t`` ended its episode (the next stored
    observation belongs to a fresh episode); ``last_value`` is ``V`` of the observation
    after the last step.
    """
    adv = torch.zeros_like(rewards)
    running = torch.zeros_like(last_value)
    next_value = last_value
    for t in range(rewards.shape[0] - 1, -1, -1):
        live = 1.0 - dones[t]
        delta = rewards[t] + gamma * next_value * live - values[t]
        running = delta + gamma * lam * live * running
        adv[t] = running
        next_value = values[t]
    return adv, adv + values


def adapt_eps(
    eps_prev: float, s_prev: float | None, s_now: float, eps_min: float, eps_max: float,
) -> float:
    """PPO-Exp's epsilon after a rollout whose exploration-advantage mean is ``s_now``.

    The relative change ``|s_now - s_prev| / max(|s_prev|, tiny)`` is clipped to
    ``[0, eps_prev / 2]``; a rise tightens epsilon by it, a fall loosens it; the result is
    clamped to ``[eps_min, eps_max]``. The first rollout (no ``s_prev``) keeps epsilon.
    """
    if s_prev is None or s_now == s_prev:
        eps = eps_prev
    else:
        rel = abs(s_now - s_prev) / max(abs(s_prev), EPS_TINY)
        delta = min(max(rel, 0.0), eps_prev / 2)
        eps = eps_prev - delta if s_now > s_prev else eps_prev + delta
    return min(max(eps, eps_min), eps_max)


class Minibatch(NamedTuple):
    """One gradient step's slice of the flattened rollout."""

    obs: torch.Tensor
    actions: torch.Tensor
    logp_old: torch.Tensor
    adv: torch.Tensor
    ret: torch.Tensor
    value_old: torch.Tensor
    ret_exp: torch.Tensor
    value_exp_old: torch.Tensor


class Losses(NamedTuple):
    """One minibatch's losses; the first six are the statistics (:data:`STAT_NAMES`)."""

    policy_loss: torch.Tensor
    value_loss: torch.Tensor
    value_exp_loss: torch.Tensor
    entropy: torch.Tensor
    approx_kl: torch.Tensor
    clip_frac: torch.Tensor
    actor: torch.Tensor
    """what the actor descends: the policy loss less the entropy bonus"""
    total: torch.Tensor
    """the actor's loss plus both value losses: what one backward pass differentiates"""


class RolloutStats(NamedTuple):
    """What one rollout measured (unscaled rewards, finished episodes only)."""

    episodes: int
    return_mean: float
    outcome_rates: dict[str, float]
    formation_error_m: float
    adv_exp_mean: float
    disturbance: float = 1.0
    """the share of the scenario's turbulence and white noise flown (the curriculum's)"""


class UpdateStats(NamedTuple):
    """What one policy update measured."""

    policy_loss: float
    value_loss: float
    value_exp_loss: float
    entropy: float
    approx_kl: float
    clip_frac: float
    eps: float
    kl_beta: float


class Rollout:
    """Storage for one rollout, allocated once: ``(T, N, ...)`` tensors."""

    def __init__(self, cfg: PPOConfig) -> None:
        t, n = cfg.n_steps, cfg.num_envs
        self.obs = torch.zeros(t, n, OBS_DIM)
        self.actions = torch.zeros(t, n, ACT_DIM)
        self.logp = torch.zeros(t, n)
        self.rewards = torch.zeros(t, n)
        self.rewards_exp = torch.zeros(t, n)
        self.dones = torch.zeros(t, n)
        self.values = torch.zeros(t, n)
        self.values_exp = torch.zeros(t, n)


class PPO:
    """A PPO-family learner bound to one vector env; its state is checkpointable."""

    def __init__(self, cfg: PPOConfig, env: TrainEnv, seed: int) -> None:
        require_same_step(env, "PPO")
        self.cfg = cfg
        self.env = env
        # The actor is built first so every variant gets the same actor for a seed.
        torch.manual_seed(seed)
        self.actor = GaussianActor(cfg.arch, cfg.hidden, cfg.log_std_init)
        self.critic = Critic(cfg.hidden)
        self.critic_exp = Critic(cfg.hidden) if cfg.algo == "ppo-exp" else None
        # One Adam and one clip over every network: each loss still trains only its own
        # network, each clipped on its own (leader_brain.learning.optim).
        self.opt = make_adam([(list(self.actor.parameters()), cfg.lr_actor),
                              (self._critic_params(), cfg.lr_critic)])
        self.clip = GroupedClip([list(self.actor.parameters()), list(self.critic.parameters()),
                                 *([list(self.critic_exp.parameters())]
                                   if self.critic_exp is not None else [])],
                                cfg.max_grad_norm)
        self.gen = torch.Generator().manual_seed(seed)
        self.buf = Rollout(cfg)
        self.adv = self.ret = self.adv_exp = self.ret_exp = torch.zeros(0)
        """advantages and returns of the last rollout, ``(T, N)`` each"""
        self.eps = cfg.eps_init
        self.s_prev: float | None = None
        self.kl_beta = cfg.kl_beta_init
        self.updates = 0
        self.env_steps = 0
        obs, _ = env.reset(seed=seed)
        self.obs = np.asarray(obs, dtype=np.float32)
        self.ep_return = np.zeros(cfg.num_envs)

    def _critic_params(self) -> list[torch.nn.Parameter]:
        params = list(self.critic.parameters())
        if self.critic_exp is not None:
            params += list(self.critic_exp.parameters())
        return params

    def _values(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.actor.norm(obs)
        v_exp = self.critic_exp(z) if self.critic_exp is not None else torch.zeros(len(obs))
        return self.critic(z), v_exp

    # ---- rollout ---------------------------------------------------------------------
    @torch.no_grad()
    def collect(self) -> RolloutStats:
        """Run ``n_steps`` env steps with the stochastic policy into the storage (in the air
        of the disturbance curriculum at this update, :meth:`PPOConfig.disturbance_fraction`)."""
        cfg, buf = self.cfg, self.buf
        air = cfg.disturbance_fraction(self.updates)
        self.env.set_disturbance_scale(air)
        returns: list[float] = []
        outcomes: list[int] = []
        form_err: list[float] = []
        for t in range(cfg.n_steps):
            obs_t = torch.from_numpy(self.obs)
            mean = self.actor.mean(obs_t)
            noise = torch.randn(mean.shape, generator=self.gen)
            action = mean + self.actor.log_std.exp() * noise
            v, v_exp = self._values(obs_t)
            obs, reward, term, trunc, info = self.env.step(action.numpy().astype(np.float64))
            reward = np.asarray(reward, dtype=np.float64)
            r_exp = np.asarray(info["reward_exp"], dtype=np.float64) * cfg.reward_scale
            r = reward * cfg.reward_scale
            done = np.logical_or(term, trunc)
            timeout = np.logical_and(trunc, np.logical_not(term))
            if timeout.any():
                # Bootstrap truncated episodes from the value of their final observation.
                fin = torch.from_numpy(np.asarray(info["final_obs"], dtype=np.float32))
                fv, fv_exp = self._values(fin)
                mask = torch.from_numpy(timeout).float()
                r = r + cfg.gamma * (fv * mask).numpy()
                r_exp = r_exp + cfg.gamma * (fv_exp * mask).numpy()
            buf.obs[t] = obs_t
            buf.actions[t] = action
            buf.logp[t] = gaussian_log_prob(mean, self.actor.log_std, action)
            buf.rewards[t] = torch.from_numpy(r).float()
            buf.rewards_exp[t] = torch.from_numpy(r_exp).float()
            buf.dones[t] = torch.from_numpy(done).float()
            buf.values[t] = v
            buf.values_exp[t] = v_exp
            self.ep_return += reward
            if done.any():
                idx = np.flatnonzero(done)
                returns += self.ep_return[idx].tolist()
                outcomes += np.asarray(info["outcome"])[idx].astype(int).tolist()
                form_err += np.asarray(info["formation_error_m"])[idx].astype(float).tolist()
                self.ep_return[idx] = 0.0
            self.obs = np.asarray(obs, dtype=np.float32)
        self.env_steps += cfg.rollout_size
        last_v, last_v_exp = self._values(torch.from_numpy(self.obs))
        self.adv, self.ret = compute_gae(buf.rewards, buf.values, buf.dones, last_v,
                                         cfg.gamma, cfg.gae_lambda)
        self.adv_exp, self.ret_exp = compute_gae(buf.rewards_exp, buf.values_exp, buf.dones,
                                                 last_v_exp, cfg.gamma, cfg.gae_lambda)
        n_ep = len(returns)
        counts = np.bincount(np.asarray(outcomes, dtype=int), minlength=len(OUTCOME_NAMES))
        rates = {name: (counts[i] / n_ep if n_ep else math.nan)
                 for i, name in enumerate(OUTCOME_NAMES) if i != Outcome.RUNNING}
        return RolloutStats(
            episodes=n_ep, return_mean=float(np.mean(returns)) if n_ep else math.nan,
            outcome_rates=rates,
            formation_error_m=float(np.mean(form_err)) if n_ep else math.nan,
            adv_exp_mean=float(self.adv_exp.mean()), disturbance=air,
        )

    # ---- update ----------------------------------------------------------------------
    def _minibatches(self) -> list[Minibatch]:
        """One epoch's shuffled minibatches; ``obs`` holds the *normalized* observations (the
        normaliser is fixed during an update, so the rollout is normalized once).

        The epoch's shuffle is three gathers (observations, actions, and the per-sample
        scalars as rows) and each minibatch is a run of them (contiguous views, no copy):
        eight gathers per minibatch cost more in dispatch than the rows they move.
        """
        cfg, buf = self.cfg, self.buf
        scalars = torch.stack([buf.logp, self.adv, self.ret, buf.values, self.ret_exp,
                               buf.values_exp]).reshape(6, -1)
        perm = torch.randperm(cfg.rollout_size, generator=self.gen)
        n_mb = cfg.rollout_size // cfg.minibatch_size
        idx = perm[: n_mb * cfg.minibatch_size]
        obs = self.actor.norm(buf.obs.reshape(-1, OBS_DIM))[idx]
        actions = buf.actions.reshape(-1, ACT_DIM)[idx]
        scalars = scalars[:, idx]
        out = []
        for k in range(n_mb):
            rows = slice(k * cfg.minibatch_size, (k + 1) * cfg.minibatch_size)
            out.append(Minibatch(obs[rows], actions[rows], *scalars[:, rows]))
        return out

    def _value_loss(self, pred: torch.Tensor, old: torch.Tensor, ret: torch.Tensor) -> torch.Tensor:
        loss = (pred - ret).square()
        if self.cfg.value_clip > 0:
            clipped = old + (pred - old).clamp(-self.cfg.value_clip, self.cfg.value_clip)
            loss = torch.maximum(loss, (clipped - ret).square())
        return 0.5 * loss.mean()

    def set_lr_fraction(self, frac: float) -> None:
        """Scale both learning rates to ``frac`` of their configured values."""
        for group, lr in zip(self.opt.param_groups, (self.cfg.lr_actor, self.cfg.lr_critic),
                             strict=True):
            group["lr"] = lr * frac

    def losses(self, mb: Minibatch) -> Losses:
        """The minibatch's losses: the policy's on the actor, one value loss per critic."""
        cfg = self.cfg
        z = mb.obs
        logp = gaussian_log_prob(self.actor.head(z), self.actor.log_std, mb.actions)
        log_ratio = logp - mb.logp_old
        ratio = log_ratio.exp()
        adv = (mb.adv - mb.adv.mean()) / (mb.adv.std() + 1e-8)
        kl = ((ratio - 1) - log_ratio).mean()
        if cfg.algo == "ppo-kl":
            pg_loss = -(ratio * adv).mean() + self.kl_beta * kl
        else:
            clipped = ratio.clamp(1 - self.eps, 1 + self.eps)
            pg_loss = -torch.minimum(ratio * adv, clipped * adv).mean()
        entropy = gaussian_entropy(self.actor.log_std)
        v_loss = self._value_loss(self.critic(z), mb.value_old, mb.ret)
        ve_loss = torch.zeros(())
        if self.critic_exp is not None:
            ve_loss = self._value_loss(self.critic_exp(z), mb.value_exp_old, mb.ret_exp)
        with torch.no_grad():
            clip_frac = ((ratio - 1).abs() > self.eps).float().mean()
        actor_loss = pg_loss - cfg.entropy_coef * entropy
        return Losses(pg_loss, v_loss, ve_loss, entropy, kl.detach(), clip_frac,
                      actor_loss, actor_loss + v_loss + ve_loss)

    def update(self) -> UpdateStats:
        """PPO epochs over the collected rollout; then adapt epsilon or the KL penalty."""
        cfg = self.cfg
        if cfg.algo == "ppo-exp" and cfg.eps_adapt:
            s_now = float(self.adv_exp.mean())
            self.eps = adapt_eps(self.eps, self.s_prev, s_now, cfg.eps_min, cfg.eps_max)
            self.s_prev = s_now
        n_mb = cfg.rollout_size // cfg.minibatch_size
        # The statistics stay on the tensor side until the update ends: one read, not six
        # per minibatch (each .item() is a synchronisation and a Python round trip).
        stats = torch.zeros(cfg.epochs * n_mb, len(STAT_NAMES))
        i = 0
        for _ in range(cfg.epochs):
            for mb in self._minibatches():
                parts = self.losses(mb)
                # One backward over the sum: the networks share no parameter, so each gets
                # exactly its own loss's gradient (leader_brain.learning.optim; the test
                # tests/test_ppo_update.py compares it with one backward per loss).
                self.opt.zero_grad(set_to_none=True)
                parts.total.backward()
                self.clip()
                self.opt.step()
                with torch.no_grad():
                    stats[i] = torch.stack(parts[:len(STAT_NAMES)])
                i += 1
        means = stats[:i].double().mean(0).numpy() if i else np.zeros(len(STAT_NAMES))
        if cfg.algo == "ppo-kl":
            # Adaptive KL penalty (Schulman et al. 2017, section 4).
            if means[4] > 1.5 * cfg.target_kl:
                self.kl_beta *= 2.0
            elif means[4] < cfg.target_kl / 1.5:
                self.kl_beta /= 2.0
        self.actor.norm.update(self.buf.obs.reshape(-1, OBS_DIM).numpy())
        self.updates += 1
        pl, vl, vel, ent, kl, cf = (float(v) for v in means)
        return UpdateStats(pl, vl, vel, ent, kl, cf, eps=self.eps, kl_beta=self.kl_beta)

    # ---- checkpointing ---------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue bit-for-bit: weights, optimizers, RNGs, env."""
        return {
            "config": dataclasses.asdict(self.cfg),
            "actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
            "critic_exp": self.critic_exp.state_dict() if self.critic_exp is not None else None,
            "opt": self.opt.state_dict(),
            "gen": self.gen.get_state(), "eps": self.eps, "s_prev": self.s_prev,
            "kl_beta": self.kl_beta, "updates": self.updates, "env_steps": self.env_steps,
            "obs": self.obs, "ep_return": self.ep_return, "env": pickle.dumps(self.env),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output (the env is replaced by the saved one)."""
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        if self.critic_exp is not None:
            self.critic_exp.load_state_dict(state["critic_exp"])
        self.opt.load_state_dict(state["opt"])
        self.gen.set_state(state["gen"])
        self.eps, self.s_prev, self.kl_beta = state["eps"], state["s_prev"], state["kl_beta"]
        self.updates, self.env_steps = state["updates"], state["env_steps"]
        self.obs, self.ep_return = state["obs"], state["ep_return"]
        self.env = pickle.loads(state["env"])
