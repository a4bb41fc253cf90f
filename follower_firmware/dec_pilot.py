"""One UAV's own actor on board (a decentralized policy, ``ppo-exp-dec`` / ``ippo``): numpy only.

With a dec policy every follower decides for itself, as in the env
(``leader_brain.learning.multiagent``). :class:`DecPilot` keeps what this UAV knows of the
swarm, from what its own radio delivered, and turns its actor's decision into a setpoint for
its own firmware:

* first hand: a neighbour's own ODOMETRY heard on the air (the uplink every UAV sends each
  period, overheard whoever it is addressed to; a copy relayed by another UAV is not first
  hand and is left out), its state at its stamp;
* the leader's table: with a dec policy the leader process sends each follower it hears, down
  the same tree and relays as setpoints (``FirmwareNode`` routes it), its table of the swarm
  in one TUNNEL (:func:`table_message`); an entry fresher than the one held replaces it;
* its own true state.

At each decision instant the held states and their ages (now minus the stamp) make this
UAV's row of the local observation (``follower_firmware.local_observation``); its actor
(``follower_firmware.dec_actor``) gives ``(a_v, alpha_phi)``, with a residual policy a
correction on the slot command this UAV computes from the same table
(``follower_firmware.slot_tracking``), sent to the firmware as a SET_ATTITUDE_TARGET with its
end-of-period targets from the UAV's own state, so the inner loop flies exactly that action
(``follower_firmware.setpoint``). The CPU time of each decision and of its forward pass alone
is kept (:attr:`DecPilot.times`) for ``swarm sitl``'s summary.

Signing: overheard states are checked on a codec of the pilot's own (its replay window apart
from the firmware's); a state whose signer's key this UAV does not hold (keys per link) cannot
be checked and is not used.
"""

from __future__ import annotations

import dataclasses
import json
import math
import struct
import time
from pathlib import Path

import numpy as np

from follower_firmware.dec_actor import DecPolicy
from follower_firmware.link import MavCodec, Signing, is_relay_only, mavlink
from follower_firmware.local_observation import LocalTask, local_observations
from follower_firmware.messages import (
    LEADER_COMPID,
    VEHICLE_COMPID,
    setpoint_message,
    state_from_message,
    unpack_air,
)
from follower_firmware.params import FirmwareParams
from follower_firmware.setpoint import end_targets
from follower_firmware.slot_tracking import local_slot_actions
from follower_firmware.swarm import NUM_UAVS

TABLE_PAYLOAD_TYPE = 0x8D01
"""TUNNEL payload type of the leader's table (MAVLink's range for private types)"""
AGE_UNHEARD = 255
"""age, in decision periods, of an entry the leader never heard (the observation clips it)"""
_ENTRY = struct.Struct("<6fB")
"""one table entry: the state (x, y, psi, phi, v, w) as float32, its age in decision periods"""
TABLE_BYTES = (NUM_UAVS - 1) * _ENTRY.size
"""the five entries a follower is sent (all but its own), 125 of TUNNEL's 128 bytes"""


def table_message(target_sysid: int, states: np.ndarray,
                  age_periods: np.ndarray) -> mavlink.MAVLink_tunnel_message:
    """The leader's table for follower ``target_sysid``: every UAV's state ``(6, 6)`` but the
    target's own, with its age ``(6,)`` in whole decision periods (clipped to 0..255).

    Ages travel in decision periods, as the env counts them; the states as float32, as every
    state on the uplink does.
    """
    me = target_sysid - 1
    ages = np.clip(np.rint(age_periods), 0, AGE_UNHEARD).astype(int).tolist()
    rows = np.asarray(states, dtype=np.float32).tolist()
    payload = b"".join(_ENTRY.pack(*rows[j], ages[j]) for j in range(NUM_UAVS) if j != me)
    return mavlink.MAVLink_tunnel_message(target_sysid, VEHICLE_COMPID, TABLE_PAYLOAD_TYPE,
                                          len(payload), list(payload) + [0] * (128 - TABLE_BYTES))


def table_entries(msg: mavlink.MAVLink_message,
                  me: int) -> list[tuple[int, np.ndarray, int]] | None:
    """(index, state, age in periods) of each entry of a table for UAV index ``me``; None if
    ``msg`` is not one (wrong type, target or length, a state that is not finite)."""
    if (msg.get_type() != "TUNNEL" or msg.payload_type != TABLE_PAYLOAD_TYPE
            or msg.payload_length != TABLE_BYTES or msg.target_system != me + 1):
        return None
    data = bytes(msg.payload[:TABLE_BYTES])
    others = [j for j in range(NUM_UAVS) if j != me]
    out = []
    for k, j in enumerate(others):
        *state, age = _ENTRY.unpack_from(data, k * _ENTRY.size)
        if not all(map(math.isfinite, state)):
            return None
        out.append((j, np.array(state, dtype=float), int(age)))
    return out


class DecPilot:
    """UAV ``index``'s knowledge of the swarm and its own actor (see the module doc)."""

    def __init__(self, index: int, actor: DecPolicy, task: LocalTask, params: FirmwareParams,
                 goal: tuple[np.ndarray, np.ndarray, float], start: np.ndarray,
                 start_s: float, signing: Signing | None = None) -> None:
        """``goal`` is the episode's (target (3,), obstacle (3,), reference heading);
        ``start`` ``(6, 6)`` the initial states, known to all at ``start_s`` (the flight
        plan's formation, as in the env)."""
        self.index = index
        self.actor = actor
        self.task = task
        self.params = params
        self.target = np.asarray(goal[0], dtype=float)[None]
        self.obstacle = np.asarray(goal[1], dtype=float)[None]
        self.ref_heading = np.array([float(goal[2])])
        self.known = np.array(start, dtype=float).reshape(NUM_UAVS, 6)
        self.stamp_s = np.full(NUM_UAVS, float(start_s))
        self._codec = MavCodec(index + 1, VEHICLE_COMPID, signing=None if signing is None
                               else dataclasses.replace(signing, store=None))
        self.heard_states = 0
        self.tables = 0
        self.bad_tables = 0
        self.times: list[tuple[int, float, float]] = []
        """per decision: its time (ms), then this thread's CPU seconds for the whole decision
        (observation, actor, setpoint) and for the actor's forward pass alone"""

    def hear_air(self, data: bytes, sender: int) -> None:
        """An air packet the radio delivered from UAV ``sender``: keep its own state."""
        try:
            pkt = unpack_air(data)
        except ValueError:
            return  # the firmware counts bad envelopes
        if not 0 <= sender < NUM_UAVS or sender == self.index:
            return
        for msg in self._codec.parse(pkt.payload, relay=True):
            if (msg.get_type() != "ODOMETRY" or is_relay_only(msg)
                    or msg.get_srcSystem() != sender + 1):
                continue  # not first hand, or not checkable with our keys
            try:
                _, state, stamp_s = state_from_message(msg)
            except ValueError:
                continue
            if stamp_s > self.stamp_s[sender]:
                self.known[sender], self.stamp_s[sender] = state, stamp_s
                self.heard_states += 1

    def take_table(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        """The leader's table (routed to us by the firmware): take every fresher entry."""
        if (msg.get_srcSystem(), msg.get_srcComponent()) != (1, LEADER_COMPID):
            self.bad_tables += 1
            return
        entries = table_entries(msg, self.index)
        if entries is None:
            self.bad_tables += 1
            return
        self.tables += 1
        dt = self.params.uplink_period_s
        for j, state, age in entries:
            stamp = -math.inf if age >= AGE_UNHEARD else now_s - age * dt
            if stamp > self.stamp_s[j] + 1e-9:
                self.known[j], self.stamp_s[j] = state, stamp

    def decide(self, now_s: float, own: np.ndarray) -> mavlink.MAVLink_message:
        """This UAV's setpoint at ``now_s`` from its own true state ``own`` (6,)."""
        t0 = time.thread_time()
        i = self.index
        self.known[i], self.stamp_s[i] = own, now_s
        known = np.zeros((1, NUM_UAVS, NUM_UAVS, 6))
        age = np.zeros((1, NUM_UAVS, NUM_UAVS))
        known[0, i] = self.known
        age[0, i] = now_s - self.stamp_s
        obs = local_observations(known, age, self.target, self.obstacle, self.ref_heading,
                                 self.task, agents=np.array([i]))
        t1 = time.thread_time()
        normalized = self.actor.act_agent(i, obs[:, 0])
        t2 = time.thread_time()
        me = np.array([i])
        base = (local_slot_actions(known, self.ref_heading, self.task, me)[:, 0]
                if self.actor.residual else None)
        action = self.actor.on_baseline(i, normalized, base)[0]
        lim = self.task.limits
        v_end = end_targets(own[4], own[5], action, self.params.uplink_period_s,
                            lim.v_min_mps, lim.v_max_mps, lim.w_max_radps)[0]
        msg = setpoint_message(i + 1, float(action[0]), float(action[1]), float(own[5]),
                               self.params, int(round(now_s * 1000)), v_end_mps=float(v_end))
        self.times.append((int(round(now_s * 1000)), time.thread_time() - t0, t2 - t1))
        return msg

    def counters(self) -> dict[str, int]:
        """What the summary reports of the pilot (its times go to :func:`write_times`: the
        summary of a lockstep flight is the same on every run of a seed)."""
        return {"dec_decisions": len(self.times), "dec_states_heard": self.heard_states,
                "dec_tables": self.tables, "dec_bad_tables": self.bad_tables}


def write_times(path: Path, times: list[tuple[int, float, float]]) -> None:
    """Write one host's decision times (:attr:`DecPilot.times`' rows) as JSON, for the
    per-step figures of ``leader_brain.sitl.parity``."""
    path.write_text(json.dumps([list(t) for t in times]))
