"""The world's rules, written once: outcomes, formation error, collision, communication
failure, obstacle hit and success, as pure functions over batched arrays.

The env core (``leader_brain.learning.core``), the SITL radio's judge
(``swarm_sitl.processes.summary``), evaluation and training statistics all call these. After
each decision step, in this order: a pair closer than ``d_cra`` is a collision
(docs/paper.md, "Corrections": ``<``, not ``<=``); more than one connected component of
the range graph (a link where the distance is below ``d_com``) is a communication failure;
any UAV inside or on the obstacle circle is a hit; the leader inside or on the target circle
with none of those is success. An episode still flying at its step limit times out.
"""

from __future__ import annotations

from enum import IntEnum
from typing import NamedTuple

import numpy as np

from follower_firmware import protocol


class Outcome(IntEnum):
    """How an episode stands after a step; the env's ``info["outcome"]`` codes."""

    RUNNING = 0
    SUCCESS = 1
    COLLISION = 2
    COMM_FAILURE = 3
    OBSTACLE = 4
    TIMEOUT = 5

    @property
    def label(self) -> str:
        """The name used in JSON, metrics and tables (``comm_failure``, ...)."""
        return self.name.lower()


OUTCOME_NAMES: tuple[str, ...] = tuple(o.label for o in Outcome)
"""labels indexed by code"""


class Judgement(NamedTuple):
    """One step's verdict over ``N`` episodes, each array ``(N,)``."""

    outcome: np.ndarray
    """Outcome codes (RUNNING where none applies; TIMEOUT is the caller's to set)"""
    collision: np.ndarray
    comm_failure: np.ndarray
    obstacle_hit: np.ndarray
    success: np.ndarray
    target_distance_m: np.ndarray
    """the leader's distance to the target centre"""


def formation_errors(pos_m: np.ndarray, ref_heading_rad: np.ndarray, bearing_rad: np.ndarray,
                     length_m: np.ndarray) -> np.ndarray:
    """Formation error per follower ``(N, 5)``: ``max(dis_a, |dis_b - l|)`` (Eq. 9-12).

    ``pos_m`` is ``(N, 6, 2)``; ``dis_a`` is the point-to-line distance from the follower to
    its baseline (the line through the leader in the slot's direction, measured from
    ``ref_heading_rad``; Eq. 10 corrected), ``dis_b`` the signed distance along it.
    """
    ang = ref_heading_rad[:, None] + bearing_rad[None, :]
    ux, uy = np.cos(ang), np.sin(ang)
    rel = pos_m[:, 1:, :] - pos_m[:, :1, :]
    dis_b = rel[..., 0] * ux + rel[..., 1] * uy
    dis_a = np.abs(-rel[..., 0] * uy + rel[..., 1] * ux)
    err: np.ndarray = np.maximum(dis_a, np.abs(dis_b - length_m[None, :]))
    return err


def inside_obstacle(pos_m: np.ndarray, obstacle: np.ndarray) -> np.ndarray:
    """Whether any UAV of ``(N, 6, 2)`` is inside the obstacle ``(N, 3)``; radius 0 never hits."""
    dx, dy = pos_m[..., 0] - obstacle[:, None, 0], pos_m[..., 1] - obstacle[:, None, 1]
    d = np.sqrt(dx * dx + dy * dy)
    hit: np.ndarray = np.any(d <= obstacle[:, None, 2], axis=-1) & (obstacle[:, 2] > 0)
    return hit


def target_distance(pos_m: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The leader's distance ``(N,)`` to the target centre ``(N, 3)``."""
    dx, dy = pos_m[:, 0, 0] - target[:, 0], pos_m[:, 0, 1] - target[:, 1]
    dist: np.ndarray = np.sqrt(dx * dx + dy * dy)
    return dist


def judge(pos_m: np.ndarray, pair_dist_m: np.ndarray, num_components: np.ndarray,
          target: np.ndarray, obstacle: np.ndarray, d_cra_m: float) -> Judgement:
    """Apply the rules to one step of ``N`` episodes.

    ``pair_dist_m`` ``(N, 15)`` and ``num_components`` ``(N,)`` describe the range graph
    (``follower_firmware.protocol``); callers that already have them (the env's lookup
    tables) pass them in, :func:`judge_states` computes them.
    """
    collision = pair_dist_m.min(axis=-1) < d_cra_m
    comm_failure = num_components > 1
    hit = inside_obstacle(pos_m, obstacle)
    d_target = target_distance(pos_m, target)
    success = (d_target <= target[:, 2]) & ~(collision | comm_failure | hit)
    outcome = np.select([collision, comm_failure, hit, success],
                        [Outcome.COLLISION, Outcome.COMM_FAILURE, Outcome.OBSTACLE,
                         Outcome.SUCCESS], Outcome.RUNNING)
    return Judgement(outcome, collision, comm_failure, hit, success, d_target)


def judge_states(states: np.ndarray, target: np.ndarray, obstacle: np.ndarray,
                 d_com_m: float, d_cra_m: float, alive: np.ndarray | None = None) -> Judgement:
    """:func:`judge` from true states ``(N, 6, >=2)``, building the range graph itself.

    ``alive`` ``(N, 6)`` (SITL only: a UAV whose process was lost) leaves the others to be
    judged among themselves: no collision or link with a lost UAV, and it forms no
    component of its own. Its frozen last position still counts for the obstacle (it was
    outside, or the flight would have ended).
    """
    pair = protocol.pair_distances(states[..., 0], states[..., 1])
    if alive is not None:
        i, j = np.array(protocol.PAIRS).T
        pair = np.where(alive[:, i] & alive[:, j], pair, np.inf)
    code = protocol.graph_codes(pair, d_com_m)
    comps = protocol.num_components(protocol.adjacency_from_codes(code))
    if alive is not None:
        comps = comps - np.sum(~alive, axis=-1)
    return judge(states[..., :2], pair, comps, target, obstacle, d_cra_m)
