"""The single-episode ``gymnasium.Env``: a thin adapter over a one-env FormationCore.

It shares the batched core with :class:`FormationVectorEnv`, so for the same seed and
actions both give identical trajectories. Actions outside [-1, 1] are clipped; NaN or
infinite actions raise ``ValueError``. ``info`` carries ``outcome`` (a name from
``swarm_sitl.model.outcome.OUTCOME_NAMES``), ``formation_error_m``, ``transmissions``
and ``reward_exp``. With ``render_mode="rgb_array"``, ``render()`` returns a top-down frame of
the formation (``leader_brain.learning.envs.render``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from leader_brain.learning.core import FormationCore, scale_actions
from leader_brain.learning.envs.render import (
    RENDER_FPS,
    RENDER_MODES,
    check_render_mode,
    render_core,
)
from leader_brain.learning.envs.vector import action_space, observation_space
from leader_brain.runtime.observation import build_observation
from swarm_sitl.model.config import Scenario, load_scenario
from swarm_sitl.model.outcome import OUTCOME_NAMES


class FormationEnv(gym.Env):
    """One formation episode: six UAVs, the leader's centralized decision every 0.5 s."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(self, task: str = "keep", overrides: Sequence[str] = (),
                 scenario: Scenario | None = None, render_mode: str | None = None) -> None:
        self.render_mode = check_render_mode(render_mode)
        self.scenario = scenario if scenario is not None else load_scenario(task, overrides)
        self.core = FormationCore(self.scenario, 1)
        self.observation_space = observation_space()
        self.action_space = action_space()
        self._started = False

    def _obs(self) -> np.ndarray:
        obs: np.ndarray = build_observation(self.core.view(), self.core.mission)[0]
        return obs

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; randomness comes only from ``seed``."""
        super().reset(seed=seed)
        if seed is None and not self._started:
            # Unseeded first reset: draw a seed from gymnasium's own entropy-seeded generator.
            seed = int(self.np_random.integers(2**63))
        self._started = True
        self.core.reset(seed=seed)
        return self._obs(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply one normalized action ``(12,)``."""
        res = self.core.step(scale_actions(np.asarray(action)[None, :], self.core))
        info = {
            "outcome": OUTCOME_NAMES[int(res.outcome[0])],
            "formation_error_m": float(res.formation_error_m[0]),
            "transmissions": int(res.transmissions[0]),
            "reward_exp": float(res.reward_exp[0]),
        }
        return (self._obs(), float(res.reward[0]), bool(res.terminated[0]),
                bool(res.truncated[0]), info)

    def render(self) -> np.ndarray | None:
        """The formation now, top-down, ``(H, W, 3)`` uint8; None without a render mode."""
        if self.render_mode is None:
            return None
        return render_core(self.core, 0)
