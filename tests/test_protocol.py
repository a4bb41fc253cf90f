"""The protocol model: Eq. (8), per-node convergence to the batched rules, relay variants."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from follower_firmware import protocol
from follower_firmware.protocol import UNREACHABLE, NodeProtocol
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.scenario import sample_episode

EQ8 = np.array([
    [0, 1, 0, 1, 0, 1],
    [1, 0, 1, 0, 0, 0],
    [0, 1, 0, 0, 0, 0],
    [1, 0, 0, 0, 1, 0],
    [0, 0, 0, 1, 0, 0],
    [1, 0, 0, 0, 0, 0],
], dtype=bool)


def test_default_initial_adjacency_is_paper_eq8(keep) -> None:
    fixed = load_scenario("keep", ["randomization.enabled=false"])
    setup = sample_episode(np.random.default_rng(0), fixed, 1)
    adj = protocol.adjacency(setup.state[0, :, :2], keep.comm.d_com_m)
    assert np.array_equal(adj, EQ8)
    dist = protocol.distances(setup.state[0, :, :2])
    assert dist[EQ8].max() <= keep.comm.d_com_m - 10.0  # every link 10 m inside range
    assert dist[~EQ8 & ~np.eye(6, dtype=bool)].min() > keep.comm.d_com_m


def test_link_is_lost_above_d_com_not_below() -> None:
    # docs/paper.md, "Corrections", Eq. 15: communication is lost when the distance exceeds d_com.
    pos = np.array([[0.0, 0.0], [29.9, 0.0], [80.0, 0.0], [0, 100], [0, 200], [0, 300]])
    adj = protocol.adjacency(pos, 30.0)
    assert adj[0, 1] and not adj[1, 2]


def test_hops_and_parents_of_eq8() -> None:
    hops = protocol.hop_counts(EQ8)
    assert hops.tolist() == [0, 1, 2, 1, 2, 1]
    assert protocol.parents(EQ8, hops).tolist() == [-1, 0, 1, 0, 3, 0]
    assert protocol.num_components(EQ8) == 1


def test_parent_tie_prefers_rank_1_3_5_before_2_4() -> None:
    adj = np.zeros((6, 6), dtype=bool)
    for i, j in [(0, 1), (0, 2), (0, 3), (1, 4), (2, 4), (3, 4), (4, 5)]:
        adj[i, j] = adj[j, i] = True
    hops = protocol.hop_counts(adj)
    parents = protocol.parents(adj, hops)
    assert parents[4] == 1  # 1, 2 and 3 all have hop 1; rank picks 1
    adj[1, 4] = adj[4, 1] = False
    assert protocol.parents(adj, protocol.hop_counts(adj))[4] == 3  # 3 before 2


def _converge(adj: np.ndarray, rounds: int = 7) -> list[NodeProtocol]:
    nodes = [NodeProtocol(i) for i in range(6)]
    for r in range(rounds):
        adverts = [n.hop for n in nodes]  # synchronous round: everyone beacons
        for i in range(6):
            for j in np.flatnonzero(adj[i]):
                nodes[j].hear(i, adverts[i], float(r))
    return nodes


@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.floats(0, 90), st.floats(0, 90)), min_size=6, max_size=6))
def test_per_node_protocol_converges_to_batched_rules(points) -> None:
    pos = np.array(points)
    adj = protocol.adjacency(pos, 30.0)
    hops = protocol.hop_counts(adj)
    parents = protocol.parents(adj, hops)
    nodes = _converge(adj)
    for i, node in enumerate(nodes):
        assert node.hop == hops[i]
        assert (node.parent if node.parent is not None else -1) == parents[i]


def test_table_lookup_equals_direct_functions() -> None:
    tables = protocol.build_tables("protocol")
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 70, (500, 6, 2))
    codes = protocol.graph_codes(protocol.pair_distances(pos[..., 0], pos[..., 1]), 30.0)
    adj = protocol.adjacency(pos, 30.0)
    assert np.array_equal(protocol.adjacency_from_codes(codes), adj)
    assert np.array_equal(tables.hops[codes], protocol.hop_counts(adj))
    assert np.array_equal(tables.num_components[codes], protocol.num_components(adj))
    assert np.array_equal(tables.transmissions[codes], protocol.deliver(adj, "protocol")
                          .transmissions)


def _stretched_chain() -> np.ndarray:
    # Leader - 1 - 2 in a line 20 m apart, 3 - 4 on the other side, 5 behind: Eq. 8 shape.
    a = math.radians(150)
    return np.array([[0, 0], [20 * math.cos(a), 20 * math.sin(a)],
                     [40 * math.cos(a), 40 * math.sin(a)], [-20 * math.cos(a), 20 * math.sin(a)],
                     [-40 * math.cos(a), 40 * math.sin(a)], [0, -18]])


def test_direct_only_loses_out_of_range_followers() -> None:
    adj = protocol.adjacency(_stretched_chain(), 30.0)
    direct = protocol.deliver(adj, "direct")
    relayed = protocol.deliver(adj, "protocol")
    assert direct.uplink.tolist() == [True, True, False, True, False, True]
    assert relayed.uplink.all()


def test_flooding_costs_more_than_the_protocol() -> None:
    adj = protocol.adjacency(_stretched_chain(), 30.0)
    flood = protocol.deliver(adj, "flooding")
    proto = protocol.deliver(adj, "protocol")
    assert np.array_equal(flood.uplink, proto.uplink)
    assert flood.transmissions > proto.transmissions
    assert proto.transmissions == 2 * (1 + 2 + 1 + 2 + 1)  # one transmission per hop, both ways


def test_node_forgets_silent_neighbours() -> None:
    node = NodeProtocol(2, neighbour_timeout_s=1.5)
    node.hear(1, 1, now_s=0.0)
    assert node.hop == 2 and node.parent == 1
    node.expire(now_s=2.0)
    assert node.hop == UNREACHABLE and node.parent is None


def test_downlink_routes_toward_the_subtree() -> None:
    leader = NodeProtocol(0)
    leader.hear(1, 1, 0.0)
    leader.note_uplink(origin=2, via=1, now_s=0.0)
    assert leader.next_hop_down(2) == 1
    assert leader.next_hop_down(1) == 1
    assert leader.next_hop_down(4) is None


def test_downlink_retraces_the_uplink_not_a_target_merely_overheard() -> None:
    """Realtime flicker: follower 2 near the edge of the leader's range. The
    leader overhears its uplink to follower 1 (so it hears 2), but 2 does not hear the
    leader (it advertises hop 2). Its setpoints must go through follower 1, the way its
    uplink came, not straight to it: every one of those was lost until the failsafe."""
    leader = NodeProtocol(0, neighbour_timeout_s=0.75)
    for k in range(4):
        t = 0.5 * k
        leader.hear(1, 1, t)
        leader.hear(2, 2, t)  # overheard: addressed to follower 1
        leader.note_uplink(origin=2, via=1, now_s=t)  # relayed by follower 1
        leader.expire(t)
        assert leader.next_hop_down(2) == 1


def test_a_route_outlives_the_uplink_that_made_it() -> None:
    """Follower 2 now hears the leader (one way) and sends its uplink there, which the
    leader does not hear: the leader keeps sending through follower 1, who still hears 2."""
    leader = NodeProtocol(0, neighbour_timeout_s=0.75)
    leader.hear(1, 1, 0.0)
    leader.note_uplink(origin=2, via=1, now_s=0.0)
    for k in range(1, 5):
        leader.hear(1, 1, 0.5 * k)
        leader.expire(0.5 * k)
        assert leader.next_hop_down(2) == 1, k
    leader.expire(10.0)
    assert leader.next_hop_down(2) is None
