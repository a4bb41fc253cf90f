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

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(self, num_envs: int, scenario: Scenario, variants: Sequence[Sequence[str]],
                 residual: str = "", residual_scale: float = 0.3,
                 residual_leader: bool = True) -> None:
        sizes = split_sizes(num_envs, len(variants))
        self.parts = [FormationVectorEnv(num_envs=size,
                                         scenario=variant_scenario(scenario, variant),
                                         residual=residual, residual_scale=residual_scale,
                                         residual_leader=residual_leader)
                      for size, variant in zip(sizes, variants, strict=True)]
        self._edges = np.cumsum([0, *sizes])
        self.scenario = scenario
        set_spaces(self, num_envs)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every share; share k draws from ``seed + k`` (so shares differ)."""
        super().reset(seed=seed)
        obs = [part.reset(seed=None if seed is None else seed + k)[0]
               for k, part in enumerate(self.parts)]
        return np.concatenate(obs), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                 np.ndarray, dict[str, Any]]:
        """Step every share on its slice of ``actions``."""
        a = np.asarray(actions)
        results = [part.step(a[lo:hi])
                   for part, lo, hi in zip(self.parts, self._edges[:-1], self._edges[1:],
                                           strict=True)]
        obs, reward, term, trunc = (np.concatenate([r[k] for r in results]) for k in range(4))
        return obs, reward, term, trunc, self._merge_infos([r[4] for r in results])

    def _merge_infos(self, infos: list[dict[str, Any]]) -> dict[str, Any]:
        # Episode-end keys appear only in the shares where an episode ended this step.
        merged: dict[str, Any] = {}
        keys = {k for info in infos for k in info}
        for key in sorted(keys):
            like = next(np.asarray(info[key]) for info in infos if key in info)
            merged[key] = np.concatenate([
                np.asarray(info[key]) if key in info
                else np.zeros((part.num_envs,) + like.shape[1:], dtype=like.dtype)
                for info, part in zip(infos, self.parts, strict=True)])
        return merged


TrainEnv = FormationVectorEnv | MixtureVectorEnv
"""what the PPO family trains on"""
