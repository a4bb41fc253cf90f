"""What the radio delivers in the env, batched: the uplink's states and the downlink's setpoints.

The same radio model as the SITL radio (``swarm_sitl.model.radio_model``), applied per hop along
the protocol's tree (``follower_firmware.protocol``): a follower's state travels from it to
its parent and on to the leader, a setpoint the reverse way; each hop is one transmission
with its own loss draw (per directed link; Gilbert-Elliott links keep their state) and delay
draw. Duplicates are not drawn: the firmware and the leader drop a repeated or older sample
(``follower_firmware.node``, ``leader_brain.runtime.leader_process``), so a copy changes
nothing a step could see.

Timing (the radio model's docstring): states are sent at each decision instant and enter
the leader's view at the first decision at or after their arrival, the newest by timestamp
winning; a setpoint takes effect from the first substep boundary at or after its arrival,
is steered to for one decision period from its arrival (``follower_firmware.setpoint``),
and the wings are levelled after that until a newer one arrives. In flight the samples still
in the air live in rings of ``slots`` decision steps (enough for the longest delay over five
hops). Besides each setpoint's action the rings keep its targets, what the firmware steers
to and the leader's prediction flies.
"""

from __future__ import annotations

import math

import numpy as np

from follower_firmware import protocol
from follower_firmware.swarm import LEADER, NUM_UAVS
from leader_brain.runtime.view import kept_decisions
from swarm_sitl.model import radio_model
from swarm_sitl.model.radio_model import LinkStates, RadioParams

_EPS_S = 1e-9
NUM_FOLLOWERS = NUM_UAVS - 1


def parent_table(tables: protocol.GraphTables) -> np.ndarray:
    """Each node's parent ``(2**15, 6)`` for every graph code (-1: leader or no path)."""
    adj = protocol.adjacency_from_codes(np.arange(2 ** len(protocol.PAIRS)))
    return protocol.parents(adj, tables.hops.astype(np.int64))


class Paths:
    """The tree paths of one decision instant: follower ``i``'s hop ``j`` goes from
    ``node[:, i, j]`` to ``node[:, i, j + 1]``; ``active[:, i, j]`` where that hop exists."""

    def __init__(self, parents: np.ndarray, reach: np.ndarray, hops: np.ndarray) -> None:
        n = parents.shape[0]
        node = np.zeros((n, NUM_FOLLOWERS, NUM_UAVS), dtype=np.int64)
        node[:, :, 0] = np.arange(1, NUM_UAVS)
        rows = np.arange(n)[:, None]
        for j in range(1, NUM_UAVS):
            prev = node[:, :, j - 1]
            nxt = parents[rows, prev]
            node[:, :, j] = np.where((prev == LEADER) | (nxt < 0), LEADER, nxt)
        depth = np.where(reach, hops, 0)
        self.node = node
        self.active = np.arange(NUM_FOLLOWERS)[None, None, :] < depth[:, :, None]
        self.reach = reach


class RadioDelivery:
    """The rings of samples in the air and the link states of ``num_envs`` episodes."""

    def __init__(self, radio: RadioParams, num_envs: int, dt_s: float, substeps: int) -> None:
        self.p = radio
        self.dt_s = dt_s
        self.substeps = substeps
        # long enough for the slowest delay over five hops, and for the leader's prediction
        self.slots = max(1 + math.ceil(NUM_FOLLOWERS * radio.max_delay_s / dt_s + _EPS_S),
                         kept_decisions(dt_s))
        n, m = num_envs, self.slots
        self.links = LinkStates(radio, (n, NUM_UAVS, NUM_UAVS))
        self.up_state = np.zeros((n, m, NUM_FOLLOWERS, 6))
        self.up_arrive = np.full((n, m, NUM_FOLLOWERS), np.inf)
        self.up_stamp = np.full((n, m, NUM_FOLLOWERS), -np.inf)
        self.cmd = np.zeros((n, m, NUM_UAVS, 2))
        self.target = np.zeros((n, m, NUM_UAVS, 2))
        self.cmd_arrive = np.full((n, m, NUM_UAVS), np.inf)
        self.cmd_stamp = np.full((n, m, NUM_UAVS), -np.inf)

    def reset(self, idx: np.ndarray) -> None:
        """Empty the air of the selected episodes."""
        self.up_arrive[idx] = np.inf
        self.up_stamp[idx] = -np.inf
        self.cmd_arrive[idx] = np.inf
        self.cmd_stamp[idx] = -np.inf
        self.links.restart(idx)

    def _hops(self, rng: np.random.Generator, paths: Paths, bad: np.ndarray | None,
              upward: bool) -> tuple[np.ndarray, np.ndarray]:
        """(delivered, total delay) ``(N, 5)`` of one message per follower along its path."""
        n = paths.node.shape[0]
        shape = (n, NUM_FOLLOWERS, NUM_FOLLOWERS)
        state = None
        if bad is not None:
            a, b = paths.node[:, :, :-1], paths.node[:, :, 1:]
            send, recv = (a, b) if upward else (b, a)
            state = bad[np.arange(n)[:, None, None], send, recv]
        lost = radio_model.lost(rng, state, shape, self.p) & paths.active
        delay = np.where(paths.active, radio_model.delays_s(rng, shape, self.p), 0.0)
        return paths.reach & ~lost.any(axis=-1), delay.sum(axis=-1)

    def links_at(self, rng: np.random.Generator, now_s: np.ndarray) -> np.ndarray | None:
        """Every link's Gilbert-Elliott state at the decision instant (None: Bernoulli)."""
        return self.links.at(rng, slice(None), now_s[:, None, None])

    def send_states(self, rng: np.random.Generator, paths: Paths, bad: np.ndarray | None,
                    states: np.ndarray, now_s: np.ndarray, step: np.ndarray) -> None:
        """Followers' states ``(N, 5, 6)`` sent up at ``now_s`` ``(N,)`` (decision ``step``)."""
        ok, delay = self._hops(rng, paths, bad, upward=True)
        slot = step % self.slots
        rows = np.arange(states.shape[0])
        self.up_state[rows, slot] = states
        self.up_arrive[rows, slot] = np.where(ok, now_s[:, None] + delay, np.inf)
        self.up_stamp[rows, slot] = now_s[:, None]

    def newest_states(self, now_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(found ``(N, 5)``, state ``(N, 5, 6)``, stamp ``(N, 5)``) of the newest samples
        arrived by ``now_s``."""
        stamp = np.where(self.up_arrive <= now_s[:, None, None] + _EPS_S, self.up_stamp,
                         -np.inf)
        pick = stamp.argmax(axis=1)
        rows, cols = np.arange(stamp.shape[0])[:, None], np.arange(NUM_FOLLOWERS)[None, :]
        best = stamp[rows, pick, cols]
        return np.isfinite(best), self.up_state[rows, pick, cols], best

    def send_commands(self, rng: np.random.Generator, paths: Paths, bad: np.ndarray | None,
                      action: np.ndarray, target: np.ndarray, now_s: np.ndarray,
                      step: np.ndarray) -> None:
        """The leader's setpoints ``(N, 6, 2)`` and their targets sent down at ``now_s``; its
        own needs no radio."""
        ok, delay = self._hops(rng, paths, bad, upward=False)
        slot = step % self.slots
        rows = np.arange(action.shape[0])
        arrive = np.empty((action.shape[0], NUM_UAVS))
        arrive[:, LEADER] = now_s
        arrive[:, 1:] = np.where(ok, now_s[:, None] + delay, np.inf)
        self.cmd[rows, slot] = action
        self.target[rows, slot] = target
        self.cmd_arrive[rows, slot] = arrive
        self.cmd_stamp[rows, slot] = now_s[:, None]

    def record(self, action: np.ndarray, target: np.ndarray, now_s: np.ndarray,
               step: np.ndarray) -> None:
        """Only remember the setpoints sent (a radio without loss or delay): the leader's
        prediction reads them."""
        slot = step % self.slots
        rows = np.arange(action.shape[0])
        self.cmd[rows, slot] = action
        self.target[rows, slot] = target
        self.cmd_stamp[rows, slot] = now_s[:, None]

    def commands(self, now_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What every UAV steers to in each substep of the step from ``now_s``: targets
        ``(N, S, 6, 2)``, the time left to reach them ``(N, S, 6)``, and the time since that
        setpoint arrived ``(N, S, 6)``.

        Per substep boundary, the newest setpoint arrived by then and the time left of its
        period (one decision period from its arrival); 0 where there is none or it is older
        (the firmware's fallback, by the time since: ``follower_firmware.setpoint``).
        """
        h = self.dt_s / self.substeps
        n = now_s.shape[0]
        target = np.zeros((n, self.substeps, NUM_UAVS, 2))
        left = np.zeros((n, self.substeps, NUM_UAVS))
        silent = np.zeros((n, self.substeps, NUM_UAVS))
        rows, cols = np.arange(n)[:, None], np.arange(NUM_UAVS)[None, :]
        for j in range(self.substeps):
            b = now_s[:, None, None] + j * h
            arrived = self.cmd_arrive <= b + _EPS_S
            stamp = np.where(arrived, self.cmd_stamp, -np.inf)
            pick = stamp.argmax(axis=1)
            heard = np.isfinite(stamp[rows, pick, cols])
            since = b[:, :, 0] - self.cmd_arrive[rows, pick, cols]
            left[:, j] = np.where(heard, np.maximum(self.dt_s - since, 0.0), 0.0)
            # before an episode's first setpoint: the wings-level rule, as after a fresh one
            silent[:, j] = np.where(heard, since, 0.0)
            target[:, j] = self.target[rows, pick, cols]
        return target, left, silent
