"""The native batched ``gymnasium.vector.VectorEnv`` over :class:`FormationCore`.

Actions are ``(num_envs, 12)`` in [-1, 1]: per UAV ``(a_v, alpha_phi)`` as a fraction of
its limit. Out-of-range values are clipped; NaN or infinite values raise ``ValueError``.
Autoreset is SAME_STEP: when an episode ends, the returned observation is already the first
one of the next episode and ``info["final_obs"]`` holds the terminal one (rows where
``info["_final_obs"]`` is True). Every step's ``info`` has arrays ``(num_envs,)``:
``reward_exp``, ``outcome`` (codes in ``swarm_sitl.model.outcome.Outcome``), ``formation_error_m``
and ``transmissions``; at episode ends also ``episode_return``, ``episode_length``,
``episode_formation_error_m`` (mean over the episode) and ``episode_transmissions``.

With ``residual`` (a controller name) the actions are corrections on top of that controller,
within ``residual_scale`` of the limits, on the followers only unless ``residual_leader``
(``leader_brain.runtime.pilot``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from leader_brain.learning.core import ACTION_DIM, FormationCore, scale_actions
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.observation import OBS_CLIP, OBS_DIM, build_observation
from leader_brain.runtime.pilot import combine_residual, residual_scales
from swarm_sitl.model.config import Scenario, load_scenario


def observation_space() -> gym.spaces.Box:
    """The single-env observation space."""
    return gym.spaces.Box(-OBS_CLIP, OBS_CLIP, (OBS_DIM,), np.float32)


def action_space() -> gym.spaces.Box:
    """The single-env action space (normalized, clipped)."""
    return gym.spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)


def set_spaces(env: gym.vector.VectorEnv, num_envs: int) -> None:
    """Give a formation vector env of ``num_envs`` its single and batched spaces."""
    env.num_envs = num_envs
    env.single_observation_space = observation_space()
    env.single_action_space = action_space()
    env.observation_space = gym.vector.utils.batch_space(env.single_observation_space, num_envs)
    env.action_space = gym.vector.utils.batch_space(env.single_action_space, num_envs)


class FormationVectorEnv(gym.vector.VectorEnv):
    """``num_envs`` formation episodes stepped as one batch."""

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int = 1, task: str = "keep", overrides: Sequence[str] = (),
                 scenario: Scenario | None = None, residual: str = "",
                 residual_scale: float = 0.3, residual_leader: bool = True,
                 **_ignored: Any) -> None:
        self.scenario = scenario if scenario is not None else load_scenario(task, overrides)
        self.core = FormationCore(self.scenario, num_envs)
        self.baseline = make_controller(residual, self.core.mission) if residual else None
        """with ``residual``: the controller the actions are added to (runtime.pilot)"""
        self.residual_scale = residual_scales(residual_scale, residual_leader)
        set_spaces(self, num_envs)
        self._ep_return = np.zeros(num_envs)
        self._ep_form = np.zeros(num_envs)
        self._ep_tx = np.zeros(num_envs)

    def _obs(self) -> np.ndarray:
        return build_observation(self.core.view(), self.core.mission)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env; ``seed`` seeds the one generator all sub-envs draw from."""
        super().reset(seed=seed)
        self.core.reset(seed=seed)
        if self.baseline is not None:
            self.baseline.reset()
        self._ep_return[:] = 0.0
        self._ep_form[:] = 0.0
        self._ep_tx[:] = 0.0
        return self._obs(), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        """Step every sub-env; finished ones are reset in the same step."""
        action = scale_actions(actions, self.core)
        if self.baseline is not None:
            action = combine_residual(self.baseline(self.core.view()), action,
                                      self.residual_scale, self.core.params.action_max)
        res = self.core.step(action)
        self._ep_return += res.reward
        self._ep_form += res.formation_error_m
        self._ep_tx += res.transmissions
        info: dict[str, Any] = {
            "reward_exp": res.reward_exp, "outcome": res.outcome,
            "formation_error_m": res.formation_error_m, "transmissions": res.transmissions,
        }
        done = res.terminated | res.truncated
        if done.any():
            final_obs = np.zeros((self.num_envs,) + self.single_observation_space.shape,
                                 dtype=np.float32)
            view = self.core.view()
            final_obs[done] = build_observation(type(view)(*(x[done] for x in view)),
                                                self.core.mission)
            length = self.core.steps.copy()
            info.update(
                final_obs=final_obs, _final_obs=done, episode_return=self._ep_return.copy(),
                episode_length=length,
                episode_formation_error_m=self._ep_form / np.maximum(length, 1),
                episode_transmissions=self._ep_tx.copy(),
            )
            self.core.reset(mask=done)
            if self.baseline is not None:
                self.baseline.reset(done)
            self._ep_return[done] = 0.0
            self._ep_form[done] = 0.0
            self._ep_tx[done] = 0.0
        obs = self._obs()
        return (obs, res.reward.astype(np.float64), res.terminated, res.truncated, info)
