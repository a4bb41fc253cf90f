"""Six learning UAVs over the batched core: :class:`MultiAgentBatch`.

The decentralized rows (``ppo-exp-dec``, ``ippo``) put an actor on every UAV. They fly the
same :class:`~leader_brain.learning.core.FormationCore` as the centralized env, one core step
per decision; only what each agent is given differs, so the single-agent vector env, this
batch and the PettingZoo env (``leader_brain.learning.envs.pettingzoo``) never run a second
simulation.

What each agent knows (``follower_firmware.local_observation``) comes from the radio as
the core models it:

* the leader knows the followers as its uplink delivered them (``core.delivered``, with
  ``core.age_s``);
* the leader's downlink, which in the centralized system carries setpoints, carries its table
  of the swarm instead: a follower the downlink reached this step takes every entry of it that
  is fresher than its own (the same relays, so the same transmissions per step);
* every UAV hears its direct radio neighbours (closer than ``d_com``) first-hand.

Each agent's action is flown by its own vehicle whether or not the leader reached it
(``core.local_actions``). The centralized critic's global state is the leader's
centralized observation built on the true states (every age zero), as MAPPO's centralized V
takes the environment's state rather than one agent's observation (marlbenchmark/on-policy,
``onpolicy/algorithms/r_mappo/algorithm/r_actor_critic.py``: ``R_Critic`` on ``cent_obs``).

The team reward is the core's reward, the same for every agent (a cooperative task).

With ``residual="slot"`` each agent's action corrects a slot command it computes itself from
the table its observation was built from (``leader_brain.runtime.dec_baseline``): the flown
action is ``clip(base + residual_scale * policy, +-max)`` (``follower_firmware.residual``),
the leader's row on the baseline alone unless ``residual_leader``.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from follower_firmware import protocol
from follower_firmware.local_observation import LOCAL_OBS_DIM, local_observations
from follower_firmware.residual import DEC_BASELINES, on_baseline, residual_scales
from follower_firmware.swarm import NUM_UAVS
from leader_brain.learning.core import FormationCore
from leader_brain.runtime.dec_baseline import DecSlotBaseline, table_view
from leader_brain.runtime.observation import OBS_DIM, build_observation
from leader_brain.runtime.view import LeaderView
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.outcome import Outcome

__all__ = ["AGENT_ACT_DIM", "LOCAL_OBS_DIM", "MAStep", "MultiAgentBatch", "STATE_DIM"]

STATE_DIM = OBS_DIM
"""the global state: the centralized observation on the true states"""
AGENT_ACT_DIM = 2
"""one agent's normalized ``(a_v, alpha_phi)``"""


class MAStep(NamedTuple):
    """One decision of every agent in every env (arrays lead with ``num_envs``)."""

    obs: np.ndarray
    """``(N, 6, LOCAL_OBS_DIM)`` after the step (a fresh episode's where one ended)"""
    state: np.ndarray
    """``(N, STATE_DIM)`` the global state, likewise"""
    reward: np.ndarray
    reward_exp: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    info: dict[str, Any]


class MultiAgentBatch:
    """``num_envs`` formation episodes in which every UAV acts on its own observation."""

    def __init__(self, scenario: Scenario, num_envs: int, autoreset: bool = True,
                 max_steps: int | None = None, residual: str = "",
                 residual_scale: float = 0.3, residual_leader: bool = True) -> None:
        radio = scenario.comm.radio
        if radio.lossy or radio.delayed:
            raise ValueError("the decentralized rows fly the ideal radio only (comm.loss_prob "
                             "and comm.latency_s 0); the scenario's radio loses or delays "
                             "packets")
        if residual not in ("", *DEC_BASELINES):
            raise ValueError(f"residual {residual!r}: a decentralized policy corrects each "
                             f"UAV's own slot command; use residual '' or one of "
                             f"{DEC_BASELINES}")
        if not 0 < residual_scale <= 1:
            raise ValueError(f"residual_scale must be in (0, 1], got {residual_scale}")
        self.core = FormationCore(scenario, num_envs)
        self.residual = residual
        self.residual_scale = residual_scale
        self.residual_leader = residual_leader
        self.baseline = DecSlotBaseline(self.core.mission) if residual else None
        """with ``residual``: the per-UAV slot commands the actions correct"""
        self._scales = residual_scales(residual_scale, residual_leader)
        self.core.local_actions = True
        self.scenario = scenario
        self.num_envs = num_envs
        self.autoreset = autoreset
        self.max_steps = scenario.max_steps if max_steps is None else max_steps
        """episodes are truncated here (at most the scenario's ``max_steps``)"""
        n = num_envs
        self.known = np.zeros((n, NUM_UAVS, NUM_UAVS, 6))
        """``known[n, i, j]``: UAV j's state as agent i knows it"""
        self.known_age_s = np.zeros((n, NUM_UAVS, NUM_UAVS))
        self._ep_return = np.zeros(n)
        self._ep_tx = np.zeros(n)

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Start every episode; returns ``(obs, state)``."""
        self.core.reset(seed=seed)
        self._restart(np.ones(self.num_envs, dtype=bool))
        if self.baseline is not None:
            self.baseline.reset()
        return self.observations(), self.global_state()

    def _restart(self, mask: np.ndarray) -> None:
        # At the start every UAV knows every other's state, as the leader's table does.
        self.known[mask] = self.core.state[mask][:, None, :, :]
        self.known_age_s[mask] = 0.0
        self._ep_return[mask] = 0.0
        self._ep_tx[mask] = 0.0

    def _hear(self) -> None:
        """Fold this step's radio into every agent's table (see the module doc)."""
        core = self.core
        state = core.state.astype(np.float64)
        self.known_age_s += core.params.dt_s
        self.known[:, 0, 1:] = core.delivered
        self.known_age_s[:, 0, 1:] = core.age_s
        self.known[:, 0, 0] = state[:, 0]
        self.known_age_s[:, 0, 0] = 0.0
        # The leader's table rides its downlink to every follower it reached.
        fresher = core.downlink[:, 1:, None] & (self.known_age_s[:, None, 0]
                                                < self.known_age_s[:, 1:])
        self.known[:, 1:] = np.where(fresher[..., None], self.known[:, None, 0],
                                     self.known[:, 1:])
        self.known_age_s[:, 1:] = np.where(fresher, self.known_age_s[:, None, 0],
                                           self.known_age_s[:, 1:])
        heard = protocol.adjacency(state[..., :2], self.scenario.comm.d_com_m)
        heard |= np.eye(NUM_UAVS, dtype=bool)
        self.known = np.where(heard[..., None], state[:, None], self.known)
        self.known_age_s = np.where(heard, 0.0, self.known_age_s)

    def observations(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Every agent's local observation ``(N, 6, LOCAL_OBS_DIM)`` (rows ``mask``)."""
        sel = slice(None) if mask is None else mask
        c = self.core
        return local_observations(self.known[sel], self.known_age_s[sel], c.target[sel],
                                  c.obstacle[sel], c.ref_heading[sel], c.mission)

    def global_state(self, mask: np.ndarray | None = None) -> np.ndarray:
        """The centralized critic's input ``(N, STATE_DIM)`` (rows ``mask``)."""
        sel = slice(None) if mask is None else mask
        c = self.core
        s = c.state[sel]
        view = table_view(s, np.zeros(s[..., 0].shape), c.ref_heading[sel], c.target[sel],
                          c.obstacle[sel], c.drift[sel], c.mission)
        return build_observation(view, c.mission)

    def _baseline(self) -> DecSlotBaseline:
        if self.baseline is None:
            raise ValueError("this batch flies no residual: it has no baseline")
        return self.baseline

    def _leader_view(self) -> LeaderView:
        c = self.core
        return table_view(self.known[:, 0], self.known_age_s[:, 0], c.ref_heading, c.target,
                          c.obstacle, c.drift, c.mission)

    def baseline_actions(self) -> np.ndarray:
        """With a residual, every agent's slot command ``(N, 6, 2)`` from its table now (the
        one its observation was built from)."""
        return self._baseline()(self._leader_view(), self.known, self.core.ref_heading)

    def agent_baseline(self, agent: int) -> np.ndarray:
        """With a residual, agent ``agent``'s slot command ``(N, 2)`` alone, as its own vehicle
        computes it (for timing one UAV's decision; fly the actions with
        :meth:`step_physical`)."""
        baseline = self._baseline()
        if agent == 0:
            return baseline.leader(self._leader_view())
        return baseline.followers(self.known, self.core.ref_heading, np.array([agent]))[:, 0]

    def physical(self, action: np.ndarray) -> np.ndarray:
        """The physical actions ``(N, 6, 2)`` of normalized ones (clipped to [-1, 1]; NaN
        raises): on the agents' slot commands now with a residual."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.num_envs, NUM_UAVS, AGENT_ACT_DIM):
            raise ValueError(f"actions must have shape ({self.num_envs}, {NUM_UAVS}, "
                             f"{AGENT_ACT_DIM}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("actions contain NaN or infinite values")
        base = None if self.baseline is None else self.baseline_actions()
        return on_baseline(a, self.core.params.action_max, base, self._scales)

    def step(self, action: np.ndarray) -> MAStep:
        """Fly normalized actions ``(N, 6, 2)`` (:meth:`physical`)."""
        return self.step_physical(self.physical(action))

    def step_physical(self, action: np.ndarray) -> MAStep:
        """Fly physical actions ``(N, 6, 2)`` as the UAVs decided them (:meth:`physical`'s,
        or each UAV's own decision, timed alone)."""
        res = self.core.step(action)
        self._hear()
        truncated = res.truncated | (~res.terminated & (self.core.steps >= self.max_steps))
        outcome = np.where(truncated, Outcome.TIMEOUT, res.outcome)
        self._ep_return += res.reward
        self._ep_tx += res.transmissions
        info: dict[str, Any] = {"reward_exp": res.reward_exp, "outcome": outcome,
                                "formation_error_m": res.formation_error_m,
                                "transmissions": res.transmissions}
        done = res.terminated | truncated
        if self.autoreset and done.any():
            info.update(final_obs=self.observations(done), final_state=self.global_state(done),
                        _final=done, episode_return=self._ep_return.copy(),
                        episode_length=self.core.steps.copy(),
                        episode_transmissions=self._ep_tx.copy())
            self.core.reset(mask=done)
            self._restart(done)
            if self.baseline is not None:
                self.baseline.reset(done)
        return MAStep(self.observations(), self.global_state(), res.reward.astype(np.float64),
                      res.reward_exp.astype(np.float64), res.terminated, truncated, info)

