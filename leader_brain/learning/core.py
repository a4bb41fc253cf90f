"""The batched formation simulation core, separate from the gymnasium adapters.

It composes the pure pieces (``swarm_sitl.model.dynamics``, ``follower_firmware.protocol``,
``swarm_sitl.model.outcome``, ``leader_brain.learning.rewards``) over ``num_envs`` episodes and
holds only state. Commands reach a follower only if the downlink reaches it at the decision
instant; an unreached follower levels its wings (``follower_firmware.setpoint``). The leader
sees each follower as last delivered by the uplink (as its sensors measured it:
``[sensor]``, ``swarm_sitl.model.sensor``), advanced by its age
(``leader_brain.runtime.view.predict``, as the leader process does). With a lossy or slow
radio (``[comm]``), every state and setpoint goes through the SITL radio's model hop by hop
(``leader_brain.learning.delivery``), on a generator of its own, and each follower steers to
its setpoint's targets substep by substep, as its firmware does. RNG order follows
``swarm_sitl.model.scenario`` so the SITL can replay the same flight.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from follower_firmware import protocol
from follower_firmware.params import FirmwareParams
from follower_firmware.setpoint import fallback_command, level_command, steer
from follower_firmware.swarm import NUM_UAVS
from leader_brain.bridge import mission_from_scenario
from leader_brain.learning import rewards
from leader_brain.learning.delivery import Paths, RadioDelivery, parent_table
from leader_brain.runtime.view import LeaderView, Limits, align_to_leader, predict, track_drift
from swarm_sitl.model import outcome as rules
from swarm_sitl.model import radio_model, sensor
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.dynamics import (
    ModelParams,
    NoiseFilter,
    NoiseParams,
    draw_noise,
    noise_filter,
    step,
)
from swarm_sitl.model.outcome import Outcome
from swarm_sitl.model.scenario import firmware_params, sample_episode
from swarm_sitl.model.turbulence import GUST_DIM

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
        self.sensor_rng = sensor.generator(None)
        """the followers' measurement errors (``swarm_sitl.model.sensor``), a stream of its own"""
        n = num_envs
        self.state = np.zeros((n, NUM_UAVS, 6), dtype=self.dtype)
        self.delivered = np.zeros((n, NUM_UAVS - 1, 6), dtype=self.dtype)
        self.age_s = np.zeros((n, NUM_UAVS - 1))
        self.target = np.zeros((n, 3))
        self.obstacle = np.zeros((n, 3))
        self.ref_heading = np.zeros(n)
        self.drift = np.zeros((n, 2))
        """the leader's drift estimate from its own track (``view.track_drift``)"""
        self.noise = NoiseParams(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n),
                                 np.zeros(n), tau_s=np.ones(n),
                                 step_s=np.full(n, self.params.dt_s), rho=np.zeros(n),
                                 gust0=np.zeros((n, NUM_UAVS + 1, GUST_DIM)))
        self._noise_filter = _own_copy(noise_filter(self.noise))
        """the noise's per-episode constants (``dynamics.noise_filter``), kept per env"""
        self.gust = np.zeros((n, NUM_UAVS + 1, GUST_DIM))
        """the turbulence field's state, a row per UAV and the swarm's shared one
        (``swarm_sitl.model.turbulence``)"""
        self.steps = np.zeros(n, dtype=np.int64)
        self.downlink = np.ones((n, NUM_UAVS), dtype=bool)
        self._dist = np.zeros(n)
        self._form_err = np.zeros(n)
        self._tables = protocol.build_tables(scenario.comm.variant)
        self.radio = scenario.comm.radio
        # With sensor noise a setpoint's targets (from the leader's measured view) are not
        # the action it was computed from, so the followers steer to them as the firmware does.
        self._ideal = not (self.radio.lossy or self.radio.delayed or scenario.sensor.enabled)
        self.radio_rng = np.random.default_rng()
        self._parents = parent_table(self._tables)
        self._air = RadioDelivery(self.radio, n, self.params.dt_s, self.params.substeps)
        self._stamp_s = np.zeros((n, NUM_UAVS - 1))
        self._code = np.zeros(n, dtype=np.int64)
        self._limits = Limits.of(self.mission)
        self._fw = firmware_params(scenario)
        """the followers' firmware parameters, as a SITL vehicle has them (its fallbacks)"""
        self._view: LeaderView | None = None
        """the view since the last step or reset: a training step asks for it twice (the
        residual's controller, then the observation) and the prediction is the step's cost"""
        lead = radio_model.report_lead_s(self.radio, self.params.dt_s, self.params.substeps)
        self._lead_steps = int(round(lead * self.params.substeps / self.params.dt_s))
        self.disturbance_scale = 1.0
        """the share of the turbulence and the white heading/roll noise flown (a training
        curriculum's calmer air, ``PPOConfig.curriculum_start``); the steady wind is kept"""
        self.local_actions = False
        """every UAV decides for itself (``multiagent.MultiAgentBatch``): its own action is
        flown whether or not the leader's downlink reached it"""

    def reset(self, seed: int | None = None, mask: np.ndarray | None = None) -> None:
        """Start new episodes in the envs selected by ``mask`` (all by default).

        ``seed`` re-seeds the core's generator before drawing (only with a full reset).
        """
        if seed is not None:
            self.rng = np.random.default_rng(seed)
            # The radio's own stream (as the SITL radio's), so loss never shifts the noise.
            self.radio_rng = np.random.default_rng([seed, 0x5AD10])
            self.sensor_rng = sensor.generator(seed)
        idx = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        if idx.size == 0:
            return
        setup = sample_episode(self.rng, self.scenario, idx.size)
        self.state[idx] = setup.state
        self._started(idx)
        self.target[idx] = setup.target
        self.obstacle[idx] = setup.obstacle
        self.ref_heading[idx] = setup.ref_heading_rad
        self.drift[idx] = 0.0
        for mine, new in zip(self.noise, setup.noise, strict=True):
            mine[idx] = new
        fresh = noise_filter(setup.noise)
        for mine, new in zip(_arrays(self._noise_filter), _arrays(fresh), strict=True):
            mine[idx] = new
        self.gust[idx] = setup.noise.gust0
        self.steps[idx] = 0
        self.delivered[idx] = setup.state[:, 1:]
        self.age_s[idx] = 0.0
        self._stamp_s[idx] = 0.0
        self._air.reset(idx)
        pair_dist = protocol.pair_distances(setup.state[..., 0], setup.state[..., 1])
        code = protocol.graph_codes(pair_dist, self.scenario.comm.d_com_m)
        self._code[idx] = code
        self.downlink[idx] = self._tables.delivered[code]
        self._dist[idx] = rules.target_distance(setup.state[..., :2], setup.target)
        # Only the envs that start over: an autoreset must not recompute the whole batch.
        heading = (setup.state[:, 0, 2] if self.mission.slot_frame == "leader"
                   else setup.ref_heading_rad)
        self._form_err[idx] = rules.formation_errors(setup.state[..., :2], heading,
                                                     self._bearing, self._length).mean(axis=-1)
        prev, self._view = self._view, None
        if prev is not None and mask is not None:
            # An autoreset asks for the view of the whole batch just before (the finished
            # episodes' last observations) and just after: the envs that did not start over
            # keep theirs, so only the new episodes' rows are computed (the prediction is
            # per sample, so the rows are the bits a full recomputation gives).
            rows = self._view_rows(idx)
            self._view = LeaderView(*(_splice(old, idx, new)
                                      for old, new in zip(prev, rows, strict=True)))

    def _started(self, idx: np.ndarray) -> None:
        """The envs ``idx`` have just been given their start states (nothing to do here; a
        backend that reports other than its state notes what it reports at the start)."""

    def advance(self, action: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """The physics of one decision step: the kinematic model (subclasses fly others)."""
        return step(self.state, action, eta, self.params)

    def _seen(self) -> np.ndarray:
        """The UAVs' states ``(N, 6, 6)`` as they report them now, to the leader's view (the
        followers up the radio, the leader its own): here the state itself, whose speed is
        the commanded one. The JSBSim core reports the firmware's reference speed instead
        of the measured airspeed (``JsbsimCore._seen``); the world's rules judge the state."""
        return self.state

    def backend_stats(self) -> dict[str, Any]:
        """What the physics reports beside the episode statistics."""
        return {"backend": "kinematic"}

    def close(self) -> None:
        """Release what the physics holds (nothing here)."""

    def view(self) -> LeaderView:
        """What the leader knows now (the same object until the next step or reset)."""
        if self._view is None:
            self._view = self._view_rows(slice(None))
        return self._view

    def _view_rows(self, idx: np.ndarray | slice) -> LeaderView:
        """What the leader knows now in the envs ``idx``."""
        now = self.steps[idx] * self.params.dt_s
        delay = self.mission.command_delay_s
        own = self._seen()[idx, 0]
        followers = predict(self.delivered[idx], now[:, None] - self.age_s[idx], now + delay,
                            self._air.target[idx][:, :, 1:], self._air.cmd_stamp[idx][:, :, 0],
                            self._limits, delay)
        return LeaderView(own, align_to_leader(followers, own, delay), self.age_s[idx],
                          self._ref_heading()[idx], self.target[idx], self.obstacle[idx],
                          self.drift[idx])

    def _targets(self, action: np.ndarray) -> np.ndarray:
        """The targets ``(N, 6, 2)`` the leader puts in this step's setpoints: from what it
        believes at this step's view (speed and roll rate: the alignment moves positions
        only)."""
        v = self.view()
        return self._limits.targets(np.concatenate([v.own[:, None], v.followers], axis=1),
                                    action)

    def _ref_heading(self) -> np.ndarray:
        return self.state[:, 0, 2] if self.mission.slot_frame == "leader" else self.ref_heading

    def formation_errors(self) -> np.ndarray:
        """Per-follower formation error ``(N, 5)`` in metres against the goal slots."""
        heading = self._ref_heading()
        return rules.formation_errors(self.state[..., :2], heading, self._bearing,
                                      self._length)

    def step(self, action: np.ndarray) -> StepResult:
        """Advance every env by one decision step under physical actions ``(N, 6, 2)``."""
        sc = self.scenario
        eta, self.gust = draw_noise(self.rng, self.noise, self.gust, self.dtype,
                                     self._noise_filter)
        if self.disturbance_scale != 1.0:
            eta = self._calmed(eta)
        own_before = self._seen()[:, 0].copy()
        if self._ideal:
            self._air.record(action, self._targets(action), self.steps * self.params.dt_s,
                             self.steps)
            flown = self.downlink[..., None] | self.local_actions
            self.state = self.advance(np.where(flown, action, self._level()), eta)
            reported = self._seen()
        else:
            self.state, reported = self._fly_radio(action, eta)
        self.steps += 1
        # from the leader's own states as it sees them (as the leader process does)
        self.drift = track_drift(self.drift, own_before, self._seen()[:, 0], self.params.dt_s)

        pos = self.state[..., :2]
        pair_dist = protocol.pair_distances(self.state[..., 0], self.state[..., 1])
        code = protocol.graph_codes(pair_dist, sc.comm.d_com_m)
        self._code = code
        reach = self._tables.delivered[code]
        if self._ideal:
            self.delivered = np.where(reach[:, 1:, None], self._measured(reported[:, 1:]),
                                      self.delivered)
            self.age_s = np.where(reach[:, 1:], 0.0, self.age_s + self.params.dt_s)
            self.downlink = reach
        else:
            self._report(code, reported)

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
        self._view = None
        return StepResult(r.total, r.exploration, terminated, truncated, outcome,
                          form_err.mean(axis=-1), self._tables.transmissions[code])


    def _calmed(self, eta: np.ndarray) -> np.ndarray:
        """``eta`` with its turbulence and white noise scaled by ``disturbance_scale``.

        The field is linear in its intensity, so this is the air of a scenario with every
        intensity scaled; the generator draws the same numbers at any scale (the episodes'
        random streams do not move with the curriculum).
        """
        s = self.disturbance_scale
        wind = np.stack([self.noise.mean_x_mps, self.noise.mean_y_mps], axis=-1)[:, None]
        out = eta * s
        out[..., :2] += (1.0 - s) * wind.astype(eta.dtype)
        return out

    def _level(self, state: np.ndarray | None = None) -> np.ndarray:
        """What a UAV without a fresh setpoint flies (``follower_firmware.setpoint``)."""
        s = self.state if state is None else state
        fw = self._fw
        return level_command(s[..., 3], s[..., 5], fw.k_bank_hz, fw.k_rate_hz, fw.w_max_radps,
                             fw.alpha_phi_max_radps2)

    def _steer(self, state: np.ndarray, target: np.ndarray, left: np.ndarray,
               silent: np.ndarray) -> np.ndarray:
        """Each UAV's accelerations ``(N, 6, 2)`` toward its setpoint's targets, or the
        firmware's fallback ``silent`` ``(N, 6)`` seconds after its last setpoint."""
        return steer_commands(state, target, left, silent, self.params, self._fw)

    def _measured(self, followers: np.ndarray) -> np.ndarray:
        """The followers' states ``(N, 5, 6)`` as this step's reports carry them: drawn once
        per step, and only with sensor noise (``swarm_sitl.model.sensor``'s contract)."""
        cfg = self.scenario.sensor
        if not cfg.enabled:
            return followers
        return sensor.measured(followers, sensor.errors(self.sensor_rng, self.num_envs), cfg)

    def _paths(self, code: np.ndarray) -> Paths:
        return Paths(self._parents[code], self._tables.delivered[code][:, 1:],
                     self._tables.hops[code][:, 1:].astype(np.int64))

    def _fly_radio(self, action: np.ndarray,
                   eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Send this decision's setpoints down, then fly each substep on what has arrived;
        returns the states at the step's end and at the next report instant."""
        now = self.steps * self.params.dt_s
        bad = self._air.links_at(self.radio_rng, now)
        self._air.send_commands(self.radio_rng, self._paths(self._code), bad, action,
                                self._targets(action), now, self.steps)
        target, left, silent = self._air.commands(now)
        self.downlink = self._air.cmd_arrive[np.arange(self.num_envs),
                                             self.steps % self._air.slots] <= now[:, None]
        return self.advance_substeps(target, left, silent, eta)

    def advance_substeps(self, target: np.ndarray, left: np.ndarray, silent: np.ndarray,
                         eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The physics of one step, each UAV steering to the targets ``(N, S, 6, 2)`` with the
        time left ``(N, S, 6)`` of each substep, or flying the firmware's fallback ``silent``
        ``(N, S, 6)`` after its last setpoint (``RadioDelivery.commands``); returns the
        states at the end and, as reported (:meth:`_seen`), at the report instant,
        ``report_lead_s`` before the end.

        The firmware steers from the vehicle's state at every substep, as a lockstep SITL
        vehicle's does; another backend overrides this to steer from its own states.
        """
        s = self.params.substeps
        fine = self.params._replace(dt_s=self.params.dt_s / s, substeps=1)
        state = reported = self.state
        for j in range(s):
            if j == s - self._lead_steps:
                reported = state
            state = step(state, self._steer(state, target[:, j], left[:, j], silent[:, j]),
                         eta, fine)
        return state, (state if self._lead_steps == 0 else reported)

    def _report(self, code: np.ndarray, reported: np.ndarray) -> None:
        """The followers' states went up at the report instant; the leader takes the newest
        arrived by now (the graph of the decision instant stands for the report's)."""
        now = self.steps * self.params.dt_s
        sent = now - self._lead_steps * self.params.dt_s / self.params.substeps
        bad = self._air.links_at(self.radio_rng, now)
        self._air.send_states(self.radio_rng, self._paths(code), bad,
                              self._measured(reported[:, 1:]), sent, self.steps)
        found, state, stamp = self._air.newest_states(now)
        newer = found & (stamp > self._stamp_s)
        self.delivered = np.where(newer[..., None], state, self.delivered)
        self._stamp_s = np.where(newer, stamp, self._stamp_s)
        self.age_s = now[:, None] - self._stamp_s


def steer_commands(state: np.ndarray, target: np.ndarray, left: np.ndarray,
                   silent: np.ndarray, p: ModelParams, fw: FirmwareParams) -> np.ndarray:
    """The firmware's accelerations ``(..., 2)`` from the states ``(..., 6)``: toward the
    setpoints' targets ``(..., 2)`` with the time ``left``, or the fallback ``silent``
    seconds after the last setpoint (:meth:`FormationCore._steer`, and the JSBSim workers')."""
    go = steer(state[..., 4], state[..., 5], target, left, p.dt_s / p.substeps,
               p.limits.a_v_max_mps2, p.limits.alpha_phi_max_radps2)
    return np.where((left > 0)[..., None], go,
                    fallback_command(silent, state[..., 3], state[..., 4], state[..., 5], fw))


def _arrays(f: NoiseFilter) -> tuple[np.ndarray, ...]:
    """The arrays of a noise filter, each ``(N, ...)``."""
    return (f.axis_rad, *f.gust)


def _own_copy(f: NoiseFilter) -> NoiseFilter:
    """A noise filter whose arrays are its own (the filters share some, and are written to
    row by row at resets)."""
    return NoiseFilter(f.axis_rad.copy(), type(f.gust)(*(a.copy() for a in f.gust)))


def _splice(old: np.ndarray, idx: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """A copy of ``old`` with the rows ``idx`` replaced by ``rows``."""
    out = np.array(old, copy=True)
    out[idx] = rows
    return out


def scale_actions(action: np.ndarray, core: FormationCore) -> np.ndarray:
    """Normalized ``(N, 12)`` actions to physical ``(N, 6, 2)``, after checking finiteness."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (core.num_envs, ACTION_DIM):
        raise ValueError(f"action must have shape ({core.num_envs}, {ACTION_DIM}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("action contains NaN or infinite values; the env only clips finite "
                         "out-of-range actions to [-1, 1]")
    physical: np.ndarray = np.clip(a, -1.0, 1.0).reshape(-1, NUM_UAVS, 2) * core.params.action_max
    return physical
