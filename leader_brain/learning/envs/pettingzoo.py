"""The formation as a PettingZoo env: six agents ``uav_0`` (the leader) .. ``uav_5``.

An adapter over a one-env :class:`~leader_brain.learning.multiagent.MultiAgentBatch`, so it
flies the same core step as the trainers (no second simulation). :func:`parallel_env` gives
the ``ParallelEnv``, :func:`env` its AEC form through PettingZoo's ``parallel_to_aec``; both
take ``max_cycles`` (decisions per episode, at most the scenario's ``max_steps``), the
convention PettingZoo's ``max_cycles_test`` checks (pettingzoo/test/max_cycles_test.py).

Every agent observes ``LOCAL_OBS_DIM`` floats (``follower_firmware.local_observation``) and
acts with its normalized ``(a_v, alpha_phi)`` in [-1, 1]; every agent gets the team reward;
``state()`` is the centralized critic's global state. All six agents finish together (a
collision, a broken radio graph, the target or the time limit ends the episode for all).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium
import numpy as np
from pettingzoo import AECEnv, ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec

from follower_firmware.local_observation import LOCAL_OBS_DIM
from follower_firmware.policy_file import OBS_CLIP
from follower_firmware.swarm import NUM_UAVS
from leader_brain.learning.multiagent import AGENT_ACT_DIM, STATE_DIM, MultiAgentBatch
from swarm_sitl.model.config import Scenario, load_scenario
from swarm_sitl.model.outcome import OUTCOME_NAMES

AGENTS = tuple(f"uav_{i}" for i in range(NUM_UAVS))


class FormationParallelEnv(ParallelEnv):  # type: ignore[misc]
    """Six UAVs deciding at once every 0.5 s on what their own radios delivered."""

    metadata = {"name": "swarm_formation_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, task: str = "keep", overrides: Sequence[str] = (),
                 scenario: Scenario | None = None, max_cycles: int | None = None) -> None:
        sc = scenario if scenario is not None else load_scenario(task, overrides)
        if max_cycles is not None and not 1 <= max_cycles <= sc.max_steps:
            raise ValueError(f"max_cycles must be in [1, {sc.max_steps}] (the scenario's "
                             f"max_steps), got {max_cycles}")
        self.batch = MultiAgentBatch(sc, 1, autoreset=False, max_steps=max_cycles)
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        # One space object per agent, built once: PettingZoo's parallel_api_test checks
        # that observation_space(agent) returns the same object every call.
        self._obs_spaces = {a: gymnasium.spaces.Box(-OBS_CLIP, OBS_CLIP, (LOCAL_OBS_DIM,),
                                                    np.float32) for a in AGENTS}
        self._act_spaces = {a: gymnasium.spaces.Box(-1.0, 1.0, (AGENT_ACT_DIM,), np.float32)
                            for a in AGENTS}
        self.state_space = gymnasium.spaces.Box(-OBS_CLIP, OBS_CLIP, (STATE_DIM,), np.float32)
        self._state = np.zeros(STATE_DIM, dtype=np.float32)
        self._started = False
        self._np_random = np.random.default_rng()

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """The (cached) observation space of ``agent``."""
        return self._obs_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Box:
        """The (cached) action space of ``agent``."""
        return self._act_spaces[agent]

    def state(self) -> np.ndarray:
        """The global state: the centralized observation on the true states."""
        return self._state.copy()

    def reset(self, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray],
                                                          dict[str, dict[str, Any]]]:
        """Start an episode; randomness comes only from ``seed`` (or a drawn one)."""
        if seed is None and not self._started:
            seed = int(self._np_random.integers(2**63))
        self._started = True
        obs, state = self.batch.reset(seed=seed)
        self._state = state[0]
        self.agents = list(AGENTS)
        return ({a: obs[0, i] for i, a in enumerate(AGENTS)},
                {a: {} for a in AGENTS})

    def step(self, actions: dict[str, np.ndarray]) -> tuple[
            dict[str, np.ndarray], dict[str, float], dict[str, bool], dict[str, bool],
            dict[str, dict[str, Any]]]:
        """Every live agent's action (a missing one flies zero)."""
        if not self.agents:
            raise ValueError("step() after the episode ended; call reset()")
        unknown = set(actions) - set(self.agents)
        if unknown:
            raise ValueError(f"actions for agents not in the episode: {sorted(unknown)}")
        a = np.zeros((1, NUM_UAVS, AGENT_ACT_DIM))
        for i, name in enumerate(AGENTS):
            if name in actions:
                a[0, i] = np.asarray(actions[name], dtype=np.float64)
        res = self.batch.step(a)
        self._state = res.state[0]
        term, trunc = bool(res.terminated[0]), bool(res.truncated[0])
        info = {"outcome": OUTCOME_NAMES[int(res.info["outcome"][0])],
                "formation_error_m": float(res.info["formation_error_m"][0]),
                "transmissions": int(res.info["transmissions"][0]),
                "reward_exp": float(res.reward_exp[0])}
        live = self.agents
        out = ({a: res.obs[0, AGENTS.index(a)] for a in live},
               {a: float(res.reward[0]) for a in live}, {a: term for a in live},
               {a: trunc for a in live}, {a: dict(info) for a in live})
        if term or trunc:
            self.agents = []
        return out


def parallel_env(max_cycles: int | None = None, **kwargs: Any) -> FormationParallelEnv:
    """The ``ParallelEnv`` (keyword arguments as :class:`FormationParallelEnv`)."""
    return FormationParallelEnv(max_cycles=max_cycles, **kwargs)


def env(max_cycles: int | None = None, **kwargs: Any) -> AECEnv:
    """The AEC form: the parallel env through PettingZoo's ``parallel_to_aec``."""
    return parallel_to_aec(parallel_env(max_cycles=max_cycles, **kwargs))
