"""The batched formation simulation core, separate from the gymnasium adapters.

It composes the pure pieces (``swarm_sitl.dynamics``, ``follower_firmware.protocol``,
``swarm_sitl.outcome``, ``leader_brain.learning.rewards``) over ``num_envs`` episodes and
holds only state. Commands reach a follower only if the downlink reaches it at the decision
instant (and, with ``comm.loss_prob``, survive the loss on each hop, as the states up the
uplink do); an unreached follower executes zero acceleration. The leader sees each follower
as last delivered by the uplink. RNG order follows ``swarm_sitl.scenario`` so the SITL can
replay the same flight.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from follower_firmware import protocol
from follower_firmware.swarm import NUM_UAVS
from leader_brain.bridge import mission_from_scenario
from leader_brain.learning import rewards
from leader_brain.runtime.view import LeaderView
from swarm_sitl import outcome as rules
from swarm_sitl.config import Scenario
from swarm_sitl.dynamics import ModelParams, NoiseParams, draw_noise, step
from swarm_sitl.outcome import Outcome
from swarm_sitl.scenario import sample_episode

ACTION_DIM = NUM_UAVS * 2
"""normalized action per env: ``(a_v, alpha_phi)`` of each UAV as a fraction of its limit"""


class StepResult(NamedTuple):
    """One decision step over all envs, each array ``(N,)``."""

    reward: np.ndarray
    reward_exp: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    outcome: np.ndarray
    formation_error_m: np.ndarray
    transmissions: np.ndarray


class FormationCore:
    """``num_envs`` formation episodes stepped together."""

    def __init__(self, scenario: Scenario, num_envs: int) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.scenario = scenario
        self.num_envs = num_envs
        self.params = ModelParams.from_config(scenario.model)
        self.mission = mission_from_scenario(scenario)
        self.dtype = np.dtype(scenario.model.dtype)
        self._bearing = np.asarray(self.mission.slot_bearing_rad)
        self._length = np.asarray(self.mission.slot_length_m)
        self.rng = np.random.default_rng()
        n = num_envs
        self.state = np.zeros((n, NUM_UAVS, 6), dtype=self.dtype)
        self.delivered = np.zeros((n, NUM_UAVS - 1, 6), dtype=self.dtype)
        self.age_s = np.zeros((n, NUM_UAVS - 1))
        self.target = np.zeros((n, 3))
        self.obstacle = np.zeros((n, 3))
        self.ref_heading = np.zeros(n)
        self.noise = NoiseParams(*(np.zeros(n) for _ in range(5)))
        self.steps = np.zeros(n, dtype=np.int64)
        self.downlink = np.ones((n, NUM_UAVS), dtype=bool)
        self._dist = np.zeros(n)
        self._form_err = np.zeros(n)
        self._tables = protocol.build_tables(scenario.comm.variant)

    def reset(self, seed: int | None = None, mask: np.ndarray | None = None) -> None:
        """Start new episodes in the envs selected by ``mask`` (all by default).

        ``seed`` re-seeds the core's generator before drawing (only with a full reset).
        """
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        idx = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        if idx.size == 0:
            return
        setup = sample_episode(self.rng, self.scenario, idx.size)
        self.state[idx] = setup.state
        self.target[idx] = setup.target
        self.obstacle[idx] = setup.obstacle
        self.ref_heading[idx] = setup.ref_heading_rad
        for mine, new in zip(self.noise, setup.noise, strict=True):
            mine[idx] = new
        self.steps[idx] = 0
        self.delivered[idx] = setup.state[:, 1:]
        self.age_s[idx] = 0.0
        pair_dist = protocol.pair_distances(setup.state[..., 0], setup.state[..., 1])
        code = protocol.graph_codes(pair_dist, self.scenario.comm.d_com_m)
        self.downlink[idx] = self._tables.delivered[code]
        self._dist[idx] = rules.target_distance(setup.state[..., :2], setup.target)
        # Only the envs that start over: an autoreset must not recompute the whole batch.
        heading = (setup.state[:, 0, 2] if self.mission.slot_frame == "leader"
                   else setup.ref_heading_rad)
        self._form_err[idx] = rules.formation_errors(setup.state[..., :2], heading,
                                                     self._bearing, self._length).mean(axis=-1)

    def advance(self, action: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """The physics of one decision step: the kinematic model (subclasses fly others)."""
        return step(self.state, action, eta, self.params)

    def backend_stats(self) -> dict[str, Any]:
        """What the physics reports beside the episode statistics."""
        return {"backend": "kinematic"}

    def close(self) -> None:
        """Release what the physics holds (nothing here)."""

    def view(self) -> LeaderView:
        """What the leader knows now."""
        heading = self.state[:, 0, 2] if self.mission.slot_frame == "leader" else self.ref_heading
        return LeaderView(self.state[:, 0], self.delivered, self.age_s, heading, self.target,
                          self.obstacle)

    def formation_errors(self) -> np.ndarray:
        """Per-follower formation error ``(N, 5)`` in metres against the goal slots."""
        heading = self.view().ref_heading_rad
        return rules.formation_errors(self.state[..., :2], heading, self._bearing,
                                      self._length)

    def step(self, action: np.ndarray) -> StepResult:
        """Advance every env by one decision step under physical actions ``(N, 6, 2)``."""
        sc = self.scenario
        eta = draw_noise(self.rng, self.noise, NUM_UAVS, self.dtype)
        act = np.where(self.downlink[..., None], action, 0.0)
        self.state = self.advance(act, eta)
        self.steps += 1

        pos = self.state[..., :2]
        pair_dist = protocol.pair_distances(self.state[..., 0], self.state[..., 1])
        code = protocol.graph_codes(pair_dist, sc.comm.d_com_m)
        reach = self._tables.delivered[code]
        up = reach[:, 1:]
        down = reach.copy()
        if sc.comm.loss_prob > 0:
            # The radio loses each packet on each hop, as the SITL radio does: a state or a
            # setpoint relayed over h hops survives with probability (1 - p)^h.
            hops = self._tables.hops[code][:, 1:].astype(float)
            survive = (1.0 - sc.comm.loss_prob) ** hops
            up = up & (self.rng.random(up.shape) < survive)
            down[:, 1:] &= self.rng.random(up.shape) < survive
        self.delivered = np.where(up[..., None], self.state[:, 1:], self.delivered)
        self.age_s = np.where(up, 0.0, self.age_s + self.params.dt_s)
        self.downlink = down

        verdict = rules.judge(pos, pair_dist, self._tables.num_components[code], self.target,
                              self.obstacle, sc.comm.d_cra_m)
        failed = verdict.collision | verdict.comm_failure | verdict.obstacle_hit
        d_now = verdict.target_distance_m
        form_err = self.formation_errors()
        rw = sc.reward
        if rw.mode == "paper":
            r = rewards.paper_reward(sc.task, pos, form_err, self.target, self.obstacle,
                                     verdict.success, verdict.collision | verdict.comm_failure,
                                     verdict.obstacle_hit, rw.paper_bonus, rw.paper_penalty)
        else:
            r = rewards.default_reward(self._dist, d_now, form_err, verdict.success, failed,
                                       rw.progress_per_m, rw.formation_weight,
                                       rw.formation_scale_m, rw.success_bonus, rw.crash_penalty,
                                       self._form_err, rw.formation_progress_per_m)
        self._dist = d_now
        self._form_err = form_err.mean(axis=-1)

        terminated = verdict.outcome != Outcome.RUNNING
        truncated = ~terminated & (self.steps >= sc.max_steps)
        outcome = np.where(truncated, Outcome.TIMEOUT, verdict.outcome)
        return StepResult(r.total, r.exploration, terminated, truncated, outcome,
                          form_err.mean(axis=-1), self._tables.transmissions[code])


def scale_actions(action: np.ndarray, core: FormationCore) -> np.ndarray:
    """Normalized ``(N, 12)`` actions to physical ``(N, 6, 2)``, after checking finiteness."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (core.num_envs, ACTION_DIM):
        raise ValueError(f"action must have shape ({core.num_envs}, {ACTION_DIM}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("action contains NaN or infinite values; the env only clips finite "
                         "out-of-range actions to [-1, 1]")
    return np.clip(a, -1.0, 1.0).reshape(-1, NUM_UAVS, 2) * core.params.action_max
