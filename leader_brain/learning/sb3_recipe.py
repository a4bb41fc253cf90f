"""Stable-Baselines3 PPO configured with our PPO recipe, for like-for-like comparisons.

:func:`recipe_ppo` builds an SB3 ``PPO`` that differs from ours only in the algorithm's
implementation: SB3's rollout buffer, GAE, minibatching, losses and optimizer step, over

* **the same networks**: our :class:`GaussianActor` (its architecture, hidden sizes, tanh,
  orthogonal initialisation, state-independent log std) and our :class:`Critic`, built
  right after SB3 seeds torch, so both sides start from the same weights for a seed;
* **the same observation normalisation**: the actor's :class:`RunningNorm`, folded in with
  each rollout's observations after the update that used it, as ours does;
* **the same env and settings**: our native vector env behind :class:`SB3VecEnv`, the
  reward scale, env count, rollout length, minibatch size, epochs, learning rate, gamma,
  lambda, clip epsilon, gradient-norm clip, entropy weight and advantage normalisation
  per minibatch.

What SB3 cannot express stays different and is named where it is reported: SB3 PPO is
PPO-Clip with a fixed epsilon (no second critic on the exploration reward and no adaptive
epsilon) and trains actor and critic with one Adam over the sum of the losses with one
gradient-norm clip (ours: one Adam per side, each clipped on its own).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np
import torch
from stable_baselines3 import PPO as SB3PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import ActorCriticPolicy

from leader_brain.learning.config import PPOConfig
from leader_brain.learning.envs import FormationVectorEnv
from leader_brain.learning.networks import Critic, GaussianActor
from leader_brain.learning.sb3_adapter import SB3VecEnv


def _policy_class(cfg: PPOConfig) -> type[ActorCriticPolicy]:
    """An SB3 policy whose networks are ours, sized by ``cfg``."""

    class RecipePolicy(ActorCriticPolicy):
        def _build(self, lr_schedule: Any) -> None:
            # Replaces SB3's extractor, heads and initialisation by our actor and critic.
            self.actor = GaussianActor(cfg.arch, cfg.hidden, cfg.log_std_init)
            self.critic = Critic(cfg.hidden)
            # typed as the base Optimizer, whose constructor takes no lr; SB3's is Adam's
            make_opt = cast(Callable[..., torch.optim.Optimizer], self.optimizer_class)
            self.optimizer = make_opt(self.parameters(), lr=lr_schedule(1),
                                      **self.optimizer_kwargs)

        def forward(self, obs: torch.Tensor, deterministic: bool = False
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
            dist = self.actor.dist(obs)
            actions = dist.mean if deterministic else dist.sample()
            return actions, self.predict_values(obs), dist.log_prob(actions).sum(-1)

        def evaluate_actions(self, obs: Any, actions: torch.Tensor
                             ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
            dist = self.actor.dist(obs)
            return (self.predict_values(obs), dist.log_prob(actions).sum(-1),
                    dist.entropy().sum(-1))

        def predict_values(self, obs: Any) -> torch.Tensor:
            values: torch.Tensor = self.critic(self.actor.norm(obs)).unsqueeze(-1)
            return values

        def _predict(self, observation: Any, deterministic: bool = False) -> torch.Tensor:
            return self.forward(observation, deterministic)[0]

    return RecipePolicy


class _NormUpdate(BaseCallback):
    """Folds each rollout's observations into the actor's normaliser after its update."""

    def __init__(self) -> None:
        super().__init__()
        self.pending: np.ndarray | None = None

    def _on_rollout_end(self) -> None:
        # SB3 updates after this hook; the statistics change only once that update is done.
        if not isinstance(self.model, OnPolicyAlgorithm):
            raise TypeError("_NormUpdate needs an on-policy SB3 model (a rollout buffer)")
        self.pending = np.array(self.model.rollout_buffer.observations, dtype=np.float64)

    def _on_rollout_start(self) -> None:
        if self.pending is not None:
            actor = cast(GaussianActor, self.model.policy.actor)  # a RecipePolicy's
            actor.norm.update(self.pending.reshape(-1, self.pending.shape[-1]))
            self.pending = None

    def _on_step(self) -> bool:
        return True


def recipe_ppo(cfg: PPOConfig, task: str, seed: int) -> tuple[Any, BaseCallback]:
    """SB3 PPO with ``cfg``'s recipe on the native env, and the callback ``learn`` needs."""
    if cfg.residual:
        raise ValueError("the SB3 recipe runs the policy alone (no residual)")
    venv = SB3VecEnv(FormationVectorEnv(num_envs=cfg.num_envs, task=task), cfg.reward_scale)
    model = SB3PPO(
        _policy_class(cfg), venv, learning_rate=cfg.lr_actor, n_steps=cfg.n_steps,
        batch_size=cfg.minibatch_size, n_epochs=cfg.epochs, gamma=cfg.gamma,
        gae_lambda=cfg.gae_lambda, clip_range=cfg.eps_init, normalize_advantage=True,
        ent_coef=cfg.entropy_coef, vf_coef=0.5, max_grad_norm=cfg.max_grad_norm,
        clip_range_vf=cfg.value_clip or None, seed=seed, device="cpu", verbose=0,
    )
    return model, _NormUpdate()


def recipe_actor(model: Any) -> GaussianActor:
    """The actor of a :func:`recipe_ppo` model."""
    actor: GaussianActor = model.policy.actor
    return actor
