"""The native batched ``gymnasium.vector.VectorEnv`` over :class:`FormationCore`.

Actions are ``(num_envs, 12)`` in [-1, 1]: per UAV ``(a_v, alpha_phi)`` as a fraction of
its limit. Out-of-range values are clipped; NaN or infinite values raise ``ValueError``.
``autoreset_mode`` is Gymnasium's (``gymnasium.vector.AutoresetMode``), declared in
``metadata["autoreset_mode"]``. The class defaults to SAME_STEP, which the trainers use: when
an episode ends, the returned observation is already the first one of the next episode, and
``info["final_obs"]`` / ``info["final_info"]`` hold the terminal observation and step info
(rows where ``_final_obs`` / ``_final_info`` are True). NEXT_STEP (the default of
``gymnasium.make_vec``, :func:`make_vector_env`) returns the terminal observation and resets at
the next step (reward 0, not done), as ``SyncVectorEnv`` does; DISABLED never resets in
``step`` (``reset(options={"reset_mask": mask})`` does).

Every step's ``info`` has arrays ``(num_envs,)``: ``reward_exp``, ``outcome`` (codes in
``swarm_sitl.model.outcome.Outcome``), ``formation_error_m`` and ``transmissions``; at episode
ends also ``episode_return``, ``episode_length``, ``episode_formation_error_m`` (mean over the
episode) and ``episode_transmissions``. Each key ``k`` has its mask ``_k``: the episode keys are
True only where an episode ended, the step keys everywhere except the sub-envs a NEXT_STEP
reset restarted.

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

from follower_firmware.policy_file import OBS_CLIP
from follower_firmware.residual import combine_residual, residual_scales
from leader_brain.learning.core import ACTION_DIM, FormationCore, scale_actions
from leader_brain.learning.envs.conventions import (
    SeedArg,
    autoreset_mode_of,
    normalize_seed,
    reset_mask_of,
    with_masks,
)
from leader_brain.learning.envs.render import RENDER_FPS, check_render_mode, render_core
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.observation import OBS_DIM, build_observation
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

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": ["rgb_array"],
                "render_fps": RENDER_FPS}

    def __init__(self, num_envs: int = 1, task: str = "keep", overrides: Sequence[str] = (),
                 scenario: Scenario | None = None, residual: str = "",
                 residual_scale: float = 0.3, residual_leader: bool = True,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
                 render_mode: str | None = None) -> None:
        self.autoreset_mode = autoreset_mode_of(autoreset_mode)
        self.render_mode = check_render_mode(render_mode)
        # Per instance, as SyncVectorEnv does: the wrappers read the mode from here.
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.scenario = scenario if scenario is not None else load_scenario(task, overrides)
        self.core = FormationCore(self.scenario, num_envs)
        self.baseline = make_controller(residual, self.core.mission) if residual else None
        """with ``residual``: the controller the actions are added to (runtime.pilot)"""
        self.residual_scale = residual_scales(residual_scale, residual_leader)
        set_spaces(self, num_envs)
        self._ep_return = np.zeros(num_envs)
        self._ep_form = np.zeros(num_envs)
        self._ep_tx = np.zeros(num_envs)
        self._ended = np.zeros(num_envs, dtype=bool)
        """sub-envs whose episode ended at the last step and that are not reset yet
        (NEXT_STEP restarts them at this step; DISABLED refuses to step them)"""

    def set_disturbance_scale(self, scale: float) -> None:
        """Fly ``scale`` (in [0, 1]) of the scenario's turbulence and white noise from the
        next step on (``FormationCore.disturbance_scale``; a training curriculum's knob)."""
        if not 0.0 <= scale <= 1.0:
            raise ValueError(f"disturbance scale must be in [0, 1], got {scale}")
        self.core.disturbance_scale = float(scale)

    def _obs(self) -> np.ndarray:
        return build_observation(self.core.view(), self.core.mission)

    def current_obs(self) -> np.ndarray:
        """The observation of every sub-env now, as the last step or reset returned it."""
        return self._obs()

    def reset(self, *, seed: SeedArg = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-env, or those of ``options["reset_mask"]``.

        ``seed``: one int seeds the one generator all sub-envs draw from; a list gives each
        sub-env its own (its start is then the single env's for that seed, and the batch
        draws its noise from the whole list).
        """
        seeds = normalize_seed(seed, self.num_envs)
        mask = reset_mask_of(options, self.num_envs)
        if isinstance(seeds, list):
            self._reset_each(seeds, mask)
        else:
            super().reset(seed=seeds)
            self.core.reset(seed=seeds, mask=mask)
        if self.baseline is not None:
            self.baseline.reset(mask)
        everyone = slice(None) if mask is None else mask
        self._ep_return[everyone] = 0.0
        self._ep_form[everyone] = 0.0
        self._ep_tx[everyone] = 0.0
        self._ended[everyone] = False
        return self._obs(), {}

    def _reset_each(self, seeds: list[int | None], mask: np.ndarray | None) -> None:
        # Each selected sub-env draws its start as the single env seeded alike does, then
        # the batch's shared streams (noise, radio) are seeded from the whole list.
        entropy = [int(self.np_random.integers(2**63)) if s is None else s for s in seeds]
        one = np.zeros(self.num_envs, dtype=bool)
        for i in range(self.num_envs) if mask is None else np.flatnonzero(mask):
            one[:] = False
            one[i] = True
            self.core.reset(seed=entropy[i], mask=one)
        noise, radio = np.random.SeedSequence(entropy).spawn(2)
        self.core.rng = np.random.default_rng(noise)
        self.core.radio_rng = np.random.default_rng(radio)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        """Step every sub-env; finished ones restart as ``autoreset_mode`` says."""
        if self.autoreset_mode is AutoresetMode.DISABLED and self._ended.any():
            raise ValueError(
                f"sub-envs {np.flatnonzero(self._ended).tolist()} have ended; with "
                "autoreset_mode DISABLED reset them first: reset(options={'reset_mask': mask})")
        action = scale_actions(actions, self.core)
        if self.baseline is not None:
            action = combine_residual(self.baseline(self.core.view()), action,
                                      self.residual_scale, self.core.params.action_max)
        res = self.core.step(action)
        self._ep_return += res.reward
        self._ep_form += res.formation_error_m
        self._ep_tx += res.transmissions
        reward = res.reward.astype(np.float64)
        term, trunc = res.terminated, res.truncated
        stepped = {"reward_exp": res.reward_exp, "outcome": res.outcome,
                   "formation_error_m": res.formation_error_m,
                   "transmissions": res.transmissions}
        restart = self._ended if self.autoreset_mode is AutoresetMode.NEXT_STEP else None
        if restart is not None and restart.any():
            # NEXT_STEP: these ended at the last step; this step only resets them (reward 0,
            # not done), as SyncVectorEnv's NEXT_STEP does. Their physics step is discarded.
            reward[restart] = 0.0
            term, trunc = term & ~restart, trunc & ~restart
            stepped["reward_exp"] = np.where(restart, 0.0, res.reward_exp)
            info = with_masks(stepped, ~restart)
        else:
            restart = None
            info = with_masks(stepped, np.ones(self.num_envs, dtype=bool))
        done = term | trunc
        if done.any():
            info.update(self._episode_info(done))
            if self.autoreset_mode is AutoresetMode.SAME_STEP:
                info.update(self._final_info(done, stepped))
                self._restart(done)
        if restart is not None:
            self._restart(restart)
        if self.autoreset_mode is not AutoresetMode.SAME_STEP:
            self._ended = done
        obs = self._obs()
        return (obs, reward, term, trunc, info)

    def _episode_info(self, done: np.ndarray) -> dict[str, Any]:
        """The finished episodes' statistics, masked to the sub-envs in ``done``."""
        length = self.core.steps.copy()
        stats = {"episode_return": np.where(done, self._ep_return, 0.0),
                 "episode_length": np.where(done, length, 0),
                 "episode_formation_error_m": np.where(done, self._ep_form
                                                       / np.maximum(length, 1), 0.0),
                 "episode_transmissions": np.where(done, self._ep_tx, 0.0)}
        return with_masks(stats, done)

    def _final_info(self, done: np.ndarray, stepped: dict[str, Any]) -> dict[str, Any]:
        """SAME_STEP: the finished sub-envs' last observation and step info (before reset)."""
        shape = self.single_observation_space.shape
        assert shape is not None  # a Box
        final_obs = np.zeros((self.num_envs, *shape), dtype=np.float32)
        view = self.core.view()
        final_obs[done] = build_observation(type(view)(*(x[done] for x in view)),
                                            self.core.mission)
        last = with_masks({k: np.array(v) for k, v in stepped.items()}, done)
        return {"final_obs": final_obs, "_final_obs": done.copy(),
                "final_info": last, "_final_info": done.copy()}

    def _restart(self, mask: np.ndarray) -> None:
        """New episodes in the sub-envs of ``mask`` (drawn from the shared generator)."""
        self.core.reset(mask=mask)
        if self.baseline is not None:
            self.baseline.reset(mask)
        self._ep_return[mask] = 0.0
        self._ep_form[mask] = 0.0
        self._ep_tx[mask] = 0.0

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One top-down frame ``(H, W, 3)`` uint8 per sub-env (``render_mode="rgb_array"``),
        as Gymnasium's vector envs return them; None without a render mode."""
        if self.render_mode is None:
            return None
        return tuple(render_core(self.core, i) for i in range(self.num_envs))


def make_vector_env(num_envs: int = 1,
                    autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
                    **kwargs: Any) -> FormationVectorEnv:
    """``gymnasium.make_vec``'s entry point: the native env, NEXT_STEP by default.

    NEXT_STEP is what ``make_vec`` gives for every other env (``SyncVectorEnv``'s default) and
    what Gymnasium's vector observation wrappers require; the trainers build
    :class:`FormationVectorEnv` directly and keep SAME_STEP.
    """
    return FormationVectorEnv(num_envs=num_envs, autoreset_mode=autoreset_mode, **kwargs)
