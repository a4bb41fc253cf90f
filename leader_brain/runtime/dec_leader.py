"""The leader's part of a decentralized policy in SITL, and the leader's decision timings.

With a dec policy (``ppo-exp-dec``, ``ippo``) the leader process decides for the leader only:
:class:`DecLeaderBrain` builds the leader's row of the local observation
(``follower_firmware.local_observation``) from the states its uplink delivered, with their
ages, runs the leader's actor, and sends its own vehicle that setpoint; a residual policy's
leader action corrects the task's slot controller's leader row on that same table and the
drift the leader tracks from its own states (``leader_brain.runtime.dec_baseline``). Instead
of a
setpoint, each follower heard gets the leader's table of the swarm (a TUNNEL,
``follower_firmware.dec_pilot.table_message``), down the same tree: the env's downlink of a
dec policy (``leader_brain.learning.multiagent``). Each follower's own actor runs in its
vehicle process. There is no healing pilot: every UAV flies its own actor.

:class:`TimedPolicy` wraps a centralized policy so the leader process can report its forward
passes alone beside its whole decisions (``swarm sitl``'s ``summary.leader``).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from follower_firmware.dec_actor import DecPolicy
from follower_firmware.dec_pilot import AGE_UNHEARD, table_message
from follower_firmware.local_observation import local_observations
from follower_firmware.messages import setpoint_message
from follower_firmware.setpoint import end_targets
from follower_firmware.swarm import NUM_UAVS
from leader_brain.runtime.brain import Decision, LeaderBrain
from leader_brain.runtime.dec_baseline import DecSlotBaseline, table_view
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.policy import Policy
from leader_brain.runtime.view import LeaderView


class DecLeaderBrain(LeaderBrain):
    """The leader's own actor of a dec policy, and the tables it sends (see the module doc)."""

    def __init__(self, mission: Mission, target: Iterable[float], obstacle: Iterable[float],
                 ref_heading_rad: float, policy: DecPolicy) -> None:
        # the state keeping is the centralized brain's; its view-based act is never asked,
        # as decide() is this class's own
        super().__init__(mission, target, obstacle, ref_heading_rad, self._no_view)
        self.policy = policy
        self.baseline = DecSlotBaseline(mission) if policy.residual else None
        """with a residual policy: the leader's slot command, the one its action corrects"""
        self.infer_s: list[float] = []
        """CPU seconds of each forward pass of the leader's actor"""
        self.first_s = np.nan
        """the first decision's time: the flight's start"""

    @staticmethod
    def _no_view(view: LeaderView) -> np.ndarray:
        """The centralized decision function's place: a dec leader has none."""
        raise TypeError("a dec leader decides on its local observation, not on a view")

    def known(self) -> tuple[np.ndarray, np.ndarray]:
        """The leader's table: every UAV's delivered state ``(6, 6)`` and its age ``(6,)``
        in seconds; one never heard is the leader's own state, unheard.

        A sample from before the first decision is as old as the flight: until then every
        UAV holds its initial state (the SITL's warm-up), which the env's agents all know at
        the start, so its age counts from the first decision.
        """
        now_s = self.stamp_s[0]
        if np.isnan(self.first_s):
            self.first_s = now_s
        heard = ~np.isnan(self.stamp_s)
        states = np.where(heard[:, None], self.states, self.states[0])
        since = np.maximum(np.where(heard, self.stamp_s, now_s), self.first_s)
        age = np.where(heard, now_s - since, AGE_UNHEARD * self.mission.dt_s)
        return states, age

    def decide(self) -> Decision:
        """The leader's setpoint and one table per follower heard (none before its own
        state)."""
        if np.isnan(self.stamp_s[0]):
            return []
        states, age = self.known()
        full = np.zeros((1, NUM_UAVS, NUM_UAVS, 6))
        ages = np.zeros((1, NUM_UAVS, NUM_UAVS))
        full[0, 0], ages[0, 0] = states, age
        obs = local_observations(full, ages, self.target, self.obstacle,
                                 np.array([self.ref_heading_rad]), self.mission,
                                 agents=np.array([0]))
        t0 = time.thread_time()
        normalized = self.policy.act_agent(0, obs[:, 0])
        self.infer_s.append(time.thread_time() - t0)
        base = None if self.baseline is None else self.baseline.leader(table_view(
            full[:, 0], ages[:, 0], np.array([self.ref_heading_rad]), self.target,
            self.obstacle, self.drift, self.mission))
        action = self.policy.on_baseline(0, normalized, base)[0]
        own = self.states[0]
        lim = self.mission.limits
        v_end = end_targets(own[4], own[5], action, self.mission.dt_s, lim.v_min_mps,
                            lim.v_max_mps, lim.w_max_radps)[0]
        self.decisions += 1
        time_ms = int(round(self.stamp_s[0] * 1000))
        out: Decision = [(1, setpoint_message(1, float(action[0]), float(action[1]),
                                              float(own[5]), self.params, time_ms,
                                              v_end_mps=float(v_end)))]
        periods = age / self.mission.dt_s
        out += [(i + 1, table_message(i + 1, states, periods))
                for i in range(1, NUM_UAVS) if not np.isnan(self.stamp_s[i])]
        return out

    def inference_s(self) -> list[float]:
        """CPU seconds of each forward pass, one per decision."""
        return self.infer_s


class TimedPolicy:
    """A centralized policy whose every forward pass is timed (CPU seconds in ``infer_s``)."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy
        self.meta: dict[str, Any] = policy.meta
        self.infer_s: list[float] = []

    def act(self, obs: np.ndarray) -> NDArray[np.float32]:
        """The wrapped policy's ``act``, timed."""
        t0 = time.thread_time()
        out = self.policy.act(obs)
        self.infer_s.append(time.thread_time() - t0)
        return out

    def act_physical(self, obs: np.ndarray) -> NDArray[np.float64]:
        """The wrapped policy's ``act_physical``, timed."""
        t0 = time.thread_time()
        out = self.policy.act_physical(obs)
        self.infer_s.append(time.thread_time() - t0)
        return out
