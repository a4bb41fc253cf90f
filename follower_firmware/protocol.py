"""The communication protocol of docs/design.md, "The protocol", written twice with the same rules.

* Batched pure functions over arrays ``(..., 6, ...)`` for the env: adjacency, connected
  components, hop counts, parents, and what each relay variant delivers and costs.
* :class:`NodeProtocol`, the per-node state machine the firmware runs: it learns neighbours
  and hop counts only from what it hears, picks a parent, and routes uplink and downlink.

Rules shared by both: the leader (node 0) has hop 0; any other node has 1 + the lowest hop
it hears, or :data:`UNREACHABLE`. A node's parent is the neighbour with the lowest hop,
ties broken by :data:`RANK` (followers nearest the leader first: 1, 3, 5 before 2, 4).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache
from typing import NamedTuple

import numpy as np

from follower_firmware.swarm import LEADER, NUM_UAVS

UNREACHABLE = 99
"""hop count of a node with no path to the leader"""
RANK = (0, 1, 3, 5, 2, 4)
"""parent preference order among equal hop counts"""
VARIANTS = ("protocol", "flooding", "direct")
ROUTE_TIMEOUT_FACTOR = 4.0
"""downlink routes outlive neighbour entries by this factor (see NodeProtocol)"""

_RANK_OF = np.argsort(np.array(RANK))  # position of each node in the preference order


def distances(pos_m: np.ndarray) -> np.ndarray:
    """Pairwise distances ``(..., n, n)`` of positions ``(..., n, 2)``."""
    d = pos_m[..., :, None, :] - pos_m[..., None, :, :]
    dist: np.ndarray = np.sqrt(np.sum(d * d, axis=-1))
    return dist


def adjacency(pos_m: np.ndarray, d_com_m: float) -> np.ndarray:
    """Boolean adjacency ``(..., n, n)``: distinct UAVs closer than ``d_com_m``."""
    dist = distances(pos_m)
    n = pos_m.shape[-2]
    return (dist < d_com_m) & ~np.eye(n, dtype=bool)


def hop_counts(adj: np.ndarray) -> np.ndarray:
    """Hops to the leader ``(..., n)`` by BFS layers; UNREACHABLE where there is no path."""
    n = adj.shape[-1]
    hops = np.full(adj.shape[:-1], UNREACHABLE, dtype=np.int64)
    hops[..., LEADER] = 0
    for _ in range(n - 1):
        via = np.where(adj, hops[..., None, :], UNREACHABLE).min(axis=-1) + 1
        hops = np.minimum(hops, np.minimum(via, UNREACHABLE))
    return hops


def parents(adj: np.ndarray, hops: np.ndarray) -> np.ndarray:
    """Parent of each node ``(..., n)``: lowest-hop neighbour, ties by RANK; -1 if none."""
    n = adj.shape[-1]
    rank = _RANK_OF[:n]
    # Order neighbours by (hop, rank) through one integer key.
    key = np.where(adj, hops[..., None, :] * n + rank, np.iinfo(np.int64).max)
    best = key.argmin(axis=-1)
    ok = (hops < UNREACHABLE) & (np.arange(n) != LEADER)
    return np.where(ok, best, -1)


def component_labels(adj: np.ndarray) -> np.ndarray:
    """Label each node with the smallest node index of its connected component."""
    n = adj.shape[-1]
    labels = np.broadcast_to(np.arange(n), adj.shape[:-1]).copy()
    for _ in range(n - 1):
        nb = np.where(adj, labels[..., None, :], n).min(axis=-1)
        labels = np.minimum(labels, nb)
    return labels


def num_components(adj: np.ndarray) -> np.ndarray:
    """Number of connected components ``(...,)``; more than one is a communication failure."""
    labels = component_labels(adj)
    count: np.ndarray = np.sum(labels == np.arange(adj.shape[-1]), axis=-1)
    return count


class Delivery(NamedTuple):
    """What one decision step of the radio delivers under a relay variant."""

    uplink: np.ndarray
    """``(..., n)`` bool: node's state reached the leader (the leader's own entry is True)"""
    downlink: np.ndarray
    """``(..., n)`` bool: the leader's setpoint reached the node"""
    transmissions: np.ndarray
    """``(...,)`` radio transmissions spent this step"""


def deliver(adj: np.ndarray, variant: str) -> Delivery:
    """Model one step of uplink (every follower's state) and downlink (every setpoint).

    * ``protocol``: each message travels along the parent tree, one transmission per hop.
    * ``flooding``: every node of the origin's component rebroadcasts every message once.
    * ``direct``: no relays; only the leader's neighbours are reached. The leader still
      transmits every setpoint, the ones for out-of-range followers are lost.
    """
    n = adj.shape[-1]
    followers = np.arange(n) != LEADER
    if variant == "protocol":
        hops = hop_counts(adj)
        reach = hops < UNREACHABLE
        cost = 2 * np.where(reach & followers, hops, 0).sum(axis=-1)
    elif variant == "flooding":
        labels = component_labels(adj)
        reach = labels == LEADER
        size = reach.sum(axis=-1)
        # Uplink: each follower's message is sent by every node in its own component.
        comp_size = (labels[..., :, None] == labels[..., None, :]).sum(axis=-1)
        cost = np.where(followers, comp_size, 0).sum(axis=-1) + (n - 1) * size
    elif variant == "direct":
        reach = adj[..., LEADER, :].copy()
        reach[..., LEADER] = True
        cost = (reach & followers).sum(axis=-1) + (n - 1)
    else:
        raise ValueError(f"unknown relay variant {variant!r}; allowed: {VARIANTS}")
    return Delivery(reach, reach.copy(), cost.astype(np.int64))


@dataclass
class NodeProtocol:
    """Per-node protocol state, driven only by what the node hears.

    Call :meth:`hear` for every packet heard (its sender and the hop count it advertises),
    :meth:`note_uplink` when an uplink packet from ``origin`` arrives from child ``via``, and
    read :attr:`hop`, :attr:`parent` and :meth:`next_hop_down`. Neighbours older than
    ``neighbour_timeout_s`` (simulation time) are forgotten; downlink routes older than
    :data:`ROUTE_TIMEOUT_FACTOR` times that.

    The downlink retraces the path the target's uplink took: each hop of it was chosen by
    a node that hears its parent, so every reversed hop is a link known to work that way.
    Merely hearing the target is not: near the edge of range, in real time, a node may hear
    a target (whose uplink it overhears) that does not hear it back, as they transmit at
    different instants from moving positions; sending to it directly then lost every
    setpoint until the failsafe tripped. A route outlives its neighbour entry so that a
    target whose uplink stops arriving (its new parent does not hear it) still gets its
    setpoints the old way, through a node that still hears it.
    """

    node_id: int
    neighbour_timeout_s: float = 1.5
    neighbours: dict[int, tuple[int, float]] = field(default_factory=dict)
    """sender -> (advertised hop, time heard)"""
    routes: dict[int, tuple[int, float]] = field(default_factory=dict)
    """downlink routing: origin -> (child it came through, time)"""
    relay: bool = True
    """false: the ``direct`` variant, no relays: a follower talks to the leader only while
    it hears the leader itself (hop 1), else it has no parent and no hop count"""

    def hear(self, sender: int, sender_hop: int, now_s: float) -> None:
        """Record that ``sender`` was heard advertising ``sender_hop``."""
        if sender != self.node_id:
            self.neighbours[sender] = (int(sender_hop), float(now_s))

    def note_uplink(self, origin: int, via: int, now_s: float) -> None:
        """Record that ``origin``'s uplink traffic reached this node through child ``via``."""
        self.routes[origin] = (via, float(now_s))

    def expire(self, now_s: float) -> None:
        """Forget neighbours and routes not refreshed within the timeout."""
        limit = now_s - self.neighbour_timeout_s
        self.neighbours = {k: v for k, v in self.neighbours.items() if v[1] >= limit}
        limit = now_s - ROUTE_TIMEOUT_FACTOR * self.neighbour_timeout_s
        self.routes = {k: v for k, v in self.routes.items() if v[1] >= limit}

    @property
    def hop(self) -> int:
        """This node's hop count to the leader."""
        if self.node_id == LEADER:
            return 0
        if not self.relay:
            return 1 if LEADER in self.neighbours else UNREACHABLE
        heard = [h for h, _ in self.neighbours.values() if h < UNREACHABLE]
        return min(min(heard) + 1, UNREACHABLE) if heard else UNREACHABLE

    @property
    def parent(self) -> int | None:
        """The neighbour uplink traffic goes to, or None (leader, or no path)."""
        if self.node_id == LEADER or self.hop >= UNREACHABLE:
            return None
        if not self.relay:
            return LEADER
        cands = [(h, int(_RANK_OF[s]), s) for s, (h, _) in self.neighbours.items()
                 if h < UNREACHABLE]
        return min(cands)[2]

    def next_hop_down(self, target: int) -> int | None:
        """Neighbour a downlink command for ``target`` goes to, or None when unknown.

        The child its uplink came through while that child is still heard; else the
        target itself if heard; else the last route (see the class doc).
        """
        route = self.routes.get(target)
        if route is not None and route[0] in self.neighbours:
            return route[0]
        if target in self.neighbours:
            return target
        return route[0] if route is not None else None


PAIRS = tuple((i, j) for i in range(NUM_UAVS) for j in range(i + 1, NUM_UAVS))
"""the 15 unordered node pairs; bit k of a graph code is pair k's link"""


class GraphTables(NamedTuple):
    """Every quantity above, precomputed for all ``2**15`` graphs on six nodes.

    Indexing with a graph code (:func:`graph_codes`) replaces the per-step graph search in
    the batched env by a table lookup with exactly the same results.
    """

    hops: np.ndarray
    """``(2**15, 6)``"""
    num_components: np.ndarray
    """``(2**15,)``"""
    delivered: np.ndarray
    """``(2**15, 6)`` uplink/downlink reach of the variant the tables were built for"""
    transmissions: np.ndarray
    """``(2**15,)``"""


def adjacency_from_codes(codes: np.ndarray) -> np.ndarray:
    """Boolean adjacency ``(..., 6, 6)`` of graph codes ``(...)``."""
    adj = np.zeros(codes.shape + (NUM_UAVS, NUM_UAVS), dtype=bool)
    for k, (i, j) in enumerate(PAIRS):
        bit = ((codes >> k) & 1).astype(bool)
        adj[..., i, j] = bit
        adj[..., j, i] = bit
    return adj


@cache
def build_tables(variant: str) -> GraphTables:
    """Tabulate hop counts, components and delivery for every six-node graph.

    Cached per variant (every env built in one process shares them), so the arrays are
    read-only: a caller that wrote into one would corrupt every other env's graph.
    """
    adj = adjacency_from_codes(np.arange(2 ** len(PAIRS)))
    link = deliver(adj, variant)
    tables = GraphTables(hop_counts(adj).astype(np.int8), num_components(adj).astype(np.int8),
                         link.uplink, link.transmissions.astype(np.int32))
    for table in tables:
        table.flags.writeable = False
    return tables


def pair_distances(x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Distances ``(N, 15)`` of the node pairs in :data:`PAIRS` from positions ``(N, 6)``."""
    i, j = np.array(PAIRS).T
    dx, dy = x_m[:, i] - x_m[:, j], y_m[:, i] - y_m[:, j]
    dist: np.ndarray = np.sqrt(dx * dx + dy * dy)  # np.hypot is several times slower here
    return dist


def graph_codes(pair_dist_m: np.ndarray, d_com_m: float) -> np.ndarray:
    """Graph codes ``(N,)`` from pair distances ``(N, 15)``: a link where distance < d_com."""
    weights = np.left_shift(1, np.arange(len(PAIRS), dtype=np.int64))
    return (pair_dist_m < d_com_m) @ weights
