"""The ``kinematic`` backend: the env's dynamics on one UAV, with the env's noise draws.

The model is ``swarm_sitl.model.dynamics.step`` on a ``(1, 1, 6)`` array, the same function the env
steps; the initial state and the noise generator's state come with the run's episode, and by
the env's RNG order contract (``swarm_sitl.model.scenario``) every vehicle draws the whole swarm's
noise and keeps its own row, so vehicle i flies exactly the noise the env gives UAV i.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from follower_firmware.swarm import NUM_UAVS
from follower_firmware.telemetry import AirData
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.dynamics import ModelParams, NoiseParams, draw_noise, step
from swarm_sitl.model.scenario import SitlEpisode, noise_generator


def own_noise(rng: np.random.Generator, noise: NoiseParams, node: int,
              dtype: np.dtype[Any]) -> np.ndarray:
    """One decision step of the swarm's noise drawn as the env draws it; UAV ``node``'s
    row ``(1, 1, 4)``."""
    eta: np.ndarray = draw_noise(rng, noise, NUM_UAVS, dtype)[:, node:node + 1]
    return eta


class KinematicBackend:
    """One UAV's true state, stepped by the env's dynamics with the env's noise draws."""

    def __init__(self, sc: Scenario, episode: SitlEpisode, node: int) -> None:
        self.node = node
        self.rng = noise_generator(episode)
        setup = episode.setup
        self.noise = setup.noise
        self.dtype = np.dtype(sc.model.dtype)
        self.params = ModelParams.from_config(sc.model)
        self.state = setup.state[:, node:node + 1].copy()  # (1, 1, 6)
        self._eta = np.zeros((1, 1, 4), dtype=self.dtype)

    @property
    def truth(self) -> np.ndarray:
        """The state ``(6,)``."""
        state: np.ndarray = self.state[0, 0]
        return state

    @property
    def air_data(self) -> AirData | None:
        """None: the planar model has no air data (telemetry derives it from the state)."""
        return None

    def draw(self) -> None:
        """Draw this decision step's noise (all six rows, as the env does; keep ours)."""
        self._eta = own_noise(self.rng, self.noise, self.node, self.dtype)

    def advance(self, command: tuple[float, float], params: ModelParams) -> None:
        """Step the model under ``command`` (a_v, alpha_phi) with the current noise."""
        act = np.asarray(command, dtype=self.dtype).reshape(1, 1, 2)
        self.state = step(self.state, act, self._eta, params)


def create(sc: Scenario, episode: SitlEpisode, node: int) -> KinematicBackend:
    """The kinematic backend of UAV ``node``."""
    return KinematicBackend(sc, episode, node)
