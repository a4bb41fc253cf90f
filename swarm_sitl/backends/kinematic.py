"""The ``kinematic`` backend: the env's dynamics on one UAV, with the env's noise draws.

The model is ``swarm_sitl.model.dynamics.step`` on a ``(1, 1, 6)`` array, the same function the env
steps; the initial state and the noise generator's state come with the run's episode, and by
the env's RNG order contract (``swarm_sitl.model.scenario``) every vehicle draws the whole swarm's
noise and keeps its own row, so vehicle i flies exactly the noise the env gives UAV i.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from follower_firmware.telemetry import AirData
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.dynamics import ModelParams, draw_noise, step
from swarm_sitl.model.scenario import SitlEpisode, noise_generator


class SwarmNoise:
    """The swarm's noise as the env draws it, for one vehicle: every step draws all six
    UAVs' rows and steps the whole swarm's turbulence field (so the stream stays the env's),
    and keeps UAV ``node``'s row."""

    def __init__(self, episode: SitlEpisode, node: int) -> None:
        self.rng = noise_generator(episode)
        self.noise = episode.setup.noise
        self.gust = self.noise.gust0.copy()
        self.node = node

    def draw(self, dtype: np.dtype[Any]) -> np.ndarray:
        """This decision step's noise rates of UAV ``node``, ``(1, 1, 4)``."""
        eta, self.gust = draw_noise(self.rng, self.noise, self.gust, dtype)
        mine: np.ndarray = eta[:, self.node:self.node + 1]
        return mine


class KinematicBackend:
    """One UAV's true state, stepped by the env's dynamics with the env's noise draws."""

    def __init__(self, sc: Scenario, episode: SitlEpisode, node: int) -> None:
        self.node = node
        self.noise = SwarmNoise(episode, node)
        setup = episode.setup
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
    def reported(self) -> np.ndarray:
        """The state as reported: the state itself (its speed is the commanded one)."""
        return self.truth

    @property
    def air_data(self) -> AirData | None:
        """None: the planar model has no air data (telemetry derives it from the state)."""
        return None

    def draw(self) -> None:
        """Draw this decision step's noise (all six rows, as the env does; keep ours)."""
        self._eta = self.noise.draw(self.dtype)

    def advance(self, command: tuple[float, float], params: ModelParams) -> None:
        """Step the model under ``command`` (a_v, alpha_phi) with the current noise."""
        act = np.asarray(command, dtype=self.dtype).reshape(1, 1, 2)
        self.state = step(self.state, act, self._eta, params)


def create(sc: Scenario, episode: SitlEpisode, node: int) -> KinematicBackend:
    """The kinematic backend of UAV ``node``."""
    return KinematicBackend(sc, episode, node)
