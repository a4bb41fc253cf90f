"""Several scenario variants trained as one batch: :class:`MixtureVectorEnv`.

Per-episode randomization (``randomization.*``) covers what ``swarm_sitl.model.scenario`` draws:
start pose, target, noise level and wind. The radio's range and loss are fixed per scenario,
so a training run that must hold up over them splits its envs into equal shares, each a
:class:`FormationVectorEnv` of its own variant (the run's scenario plus that variant's
overrides), and steps them together. Observations, rewards and ``info`` arrays are the
shares' in order, so a learner sees one ``num_envs`` batch.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from leader_brain.learning.envs.conventions import SeedArg, normalize_seed, reset_mask_of
from leader_brain.learning.envs.vector import FormationVectorEnv, set_spaces
from swarm_sitl.model.config import Scenario, scenario_from_dict, scenario_to_dict
from swarm_sitl.model.config import apply_overrides as apply_to_dict


def variant_scenario(base: Scenario, overrides: Sequence[str]) -> Scenario:
    """``base`` with ``overrides`` (``SECTION.FIELD=VALUE``) applied; ConfigError if bad."""
    return scenario_from_dict(apply_to_dict(scenario_to_dict(base), overrides))


def split_sizes(num_envs: int, shares: int) -> list[int]:
    """``num_envs`` split into ``shares`` sizes differing by at most one."""
    if not 1 <= shares <= num_envs:
        raise ValueError(f"need 1 <= variants <= num_envs, got {shares} variants for "
                         f"{num_envs} envs")
    base, extra = divmod(num_envs, shares)
    return [base + (k < extra) for k in range(shares)]


class MixtureVectorEnv(gym.vector.VectorEnv):
    """Equal shares of ``num_envs``, each flying ``scenario`` plus one variant's overrides."""

    metadata = FormationVectorEnv.metadata

    def __init__(self, num_envs: int, scenario: Scenario, variants: Sequence[Sequence[str]],
                 residual: str = "", residual_scale: float = 0.3,
                 residual_leader: bool = True,
                 autoreset_mode: AutoresetMode | str = AutoresetMode.SAME_STEP,
                 render_mode: str | None = None) -> None:
        sizes = split_sizes(num_envs, len(variants))
        self.parts = [FormationVectorEnv(num_envs=size,
                                         scenario=variant_scenario(scenario, variant),
                                         residual=residual, residual_scale=residual_scale,
                                         residual_leader=residual_leader,
                                         autoreset_mode=autoreset_mode, render_mode=render_mode)
                      for size, variant in zip(sizes, variants, strict=True)]
        self.autoreset_mode = self.parts[0].autoreset_mode
        self.render_mode = self.parts[0].render_mode
        self.metadata = self.parts[0].metadata
        self._edges = np.cumsum([0, *sizes])
        self.scenario = scenario
        set_spaces(self, num_envs)

    def reset(self, *, seed: SeedArg = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every share (or those sub-envs of ``options["reset_mask"]``); with one int
        share k draws from ``seed + k`` (so shares differ), a list is split between shares."""
        seeds = normalize_seed(seed, self.num_envs)
        mask = reset_mask_of(options, self.num_envs)
        if not isinstance(seeds, list):
            super().reset(seed=seeds)
        obs = []
        for k, (part, lo, hi) in enumerate(self._slices()):
            part_seed = (seeds[lo:hi] if isinstance(seeds, list)
                         else None if seeds is None else seeds + k)
            if mask is not None and not mask[lo:hi].any():
                obs.append(part.current_obs())
                continue
            part_options = None if mask is None else {"reset_mask": mask[lo:hi].copy()}
            obs.append(part.reset(seed=part_seed, options=part_options)[0])
        return np.concatenate(obs), {}

    def set_disturbance_scale(self, scale: float) -> None:
        """Every share flies ``scale`` of its turbulence and white noise (the vector env's)."""
        for part in self.parts:
            part.set_disturbance_scale(scale)

    def _slices(self) -> list[tuple[FormationVectorEnv, int, int]]:
        return [(part, int(lo), int(hi))
                for part, lo, hi in zip(self.parts, self._edges[:-1], self._edges[1:],
                                        strict=True)]

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        """Step every share on its slice of ``actions``."""
        a = np.asarray(actions)
        results = [part.step(a[lo:hi]) for part, lo, hi in self._slices()]
        obs, reward, term, trunc = (np.concatenate([r[k] for r in results]) for k in range(4))
        return obs, reward, term, trunc, self._merge_infos([r[4] for r in results])

    def _merge_infos(self, infos: list[dict[str, Any]]) -> dict[str, Any]:
        # Episode-end keys appear only in the shares where an episode ended this step; a
        # share without a key gets zeros, so its ``_key`` mask is False there. Nested dicts
        # (``final_info``) merge the same way.
        merged: dict[str, Any] = {}
        keys = {k for info in infos for k in info}
        for key in sorted(keys):
            if any(isinstance(info.get(key), dict) for info in infos):
                merged[key] = self._merge_infos([info.get(key, {}) for info in infos])
                continue
            like = next(np.asarray(info[key]) for info in infos if key in info)
            merged[key] = np.concatenate([
                np.asarray(info[key]) if key in info
                else np.zeros((part.num_envs,) + like.shape[1:], dtype=like.dtype)
                for info, part in zip(infos, self.parts, strict=True)])
        return merged

    def render(self) -> tuple[np.ndarray, ...] | None:
        """One frame per sub-env, in order (``render_mode="rgb_array"``); else None."""
        if self.render_mode is None:
            return None
        return tuple(frame for part in self.parts for frame in part.render() or ())


TrainEnv = FormationVectorEnv | MixtureVectorEnv
"""what the PPO family trains on"""
