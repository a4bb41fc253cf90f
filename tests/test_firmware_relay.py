"""Relays along a chain of nodes, and a node fed garbage that keeps flying."""

from __future__ import annotations

import math
import random

import numpy as np

from follower_firmware.link import MavCodec, mavlink
from follower_firmware.messages import (
    AirPacket,
    decode_state,
    encode_setpoint,
    encode_state,
    pack_air,
)
from follower_firmware.node import FirmwareNode
from follower_firmware.params import FirmwareParams, Home
from follower_firmware.protocol import UNREACHABLE

# A chain leader(0) - node 1 - node 2: node 2 is out of the leader's range.
CHAIN = {0: (1,), 1: (0, 2), 2: (1,)}
STATES = [np.array([0.0, 20.0 * k, math.pi / 2, 0.0, 15.0, 0.0]) for k in range(3)]


class Radio:
    """Deliver every packet to the sender's neighbours until nothing more is sent."""

    def __init__(self, nodes: list[FirmwareNode]) -> None:
        self.nodes = nodes
        self.sent: list[AirPacket] = []

    def run(self, pending: list[AirPacket], now_s: float) -> None:
        while pending:
            pkt = pending.pop(0)
            self.sent.append(pkt)
            for j in CHAIN[pkt.src_node]:
                self.nodes[j].receive_air(pack_air(pkt), pkt.src_node, now_s)
                pending += self.nodes[j].flush(now_s).air

    def step(self, now_s: float) -> None:
        for node, state in zip(self.nodes, STATES, strict=True):
            self.run(node.update(now_s, state).air, now_s)


def _chain() -> tuple[list[FirmwareNode], Radio]:
    nodes = [FirmwareNode(k + 1, FirmwareParams(), Home()) for k in range(3)]
    return nodes, Radio(nodes)


def test_chain_relays_uplink_and_downlink_unchanged() -> None:
    nodes, radio = _chain()
    for k in range(3):  # three decision steps to learn hops and routes
        radio.step(0.5 * k)
    assert [n.protocol.hop for n in nodes] == [0, 1, 2]
    assert nodes[2].protocol.parent == 1 and nodes[1].protocol.parent == 0
    own = [p for p in radio.sent if p.src_node == 2 and p.next_hop == 1]
    assert own, "node 2 never sent its state to its parent"
    relayed = [p for p in radio.sent if p.src_node == 1 and p.payload == own[-1].payload]
    assert relayed and relayed[0].next_hop == 0  # forwarded byte-identical to the leader
    inbox = nodes[0].take_uplink()
    assert own[-1].payload in inbox
    assert {decode_state(f)[0] for f in inbox} == {1, 2, 3}  # leader's own state included

    frame = encode_setpoint(3, 0.9, -0.2, 0.0, nodes[0].params, seq=42)
    nodes[0].receive_companion(frame, 1.1)
    radio.run(nodes[0].flush(1.1).air, 1.1)
    hops = [(p.src_node, p.next_hop) for p in radio.sent[-2:]]
    assert hops == [(0, 1), (1, 2)]
    assert all(p.payload == frame for p in radio.sent[-2:])  # unchanged through the relay
    assert [p.hop for p in radio.sent[-2:]] == [0, 1]  # each transmitter's own hop
    cmds = [n.update(1.1, s).command for n, s in zip(nodes, STATES, strict=True)]
    assert cmds[2] == (float(np.float32(0.9)), float(np.float32(-0.2)))
    assert cmds[1] == (0.0, 0.0) and nodes[1].counters.setpoints_applied == 0
    assert nodes[1].counters.relayed_down == 1


def test_direct_variant_relays_nothing() -> None:
    """Without relays (comm.variant = "direct") the chain's far node never reaches the
    leader: no parent, no hop count, its state never relayed, no setpoint routed to it."""
    nodes = [FirmwareNode(k + 1, FirmwareParams(), Home(), relay=False) for k in range(3)]
    radio = Radio(nodes)
    for k in range(3):
        radio.step(0.5 * k)
    assert [n.protocol.hop for n in nodes][1:] == [1, UNREACHABLE]
    assert nodes[1].protocol.parent == 0 and nodes[2].protocol.parent is None
    assert nodes[1].counters.relayed_up == 0
    assert {decode_state(f)[0] for f in nodes[0].take_uplink()} == {1, 2}
    nodes[0].receive_companion(encode_setpoint(3, 0.9, -0.2, 0.0, nodes[0].params), 1.1)
    radio.run(nodes[0].flush(1.1).air, 1.1)
    assert nodes[1].counters.relayed_down == 0
    assert nodes[2].counters.setpoints_applied == 0


def test_unknown_route_is_dropped_and_counted() -> None:
    nodes, _ = _chain()
    nodes[0].receive_companion(encode_setpoint(5, 0.0, 0.0, 0.0, nodes[0].params), 0.0)
    assert nodes[0].flush(0.0).air == []
    assert nodes[0].counters.dropped_no_route == 1


def _v1_frame(msg: mavlink.MAVLink_message) -> bytes:
    return bytes(msg.pack(mavlink.MAVLink(None, 1, 191), force_mavlink1=True))


def test_garbage_and_malformed_input_is_counted_and_node_keeps_flying() -> None:
    p = FirmwareParams()
    node = FirmwareNode(2, p, Home())
    rng = random.Random(7)
    good = encode_setpoint(2, 0.5, 0.1, 0.0, p)
    bad_crc = bytearray(good)
    bad_crc[-2] ^= 0x55
    wrong_sysid = encode_setpoint(4, 0.5, 0.1, 0.0, p)
    nan_sp = encode_setpoint(2, math.nan, 0.0, 0.0, p)
    v1 = _v1_frame(mavlink.MAVLink_heartbeat_message(1, 0, 0, 0, 0, 3))
    nan_state = encode_state(3, np.full(6, np.nan), 0.0)
    kinds = [bytes(bad_crc), good[:7], good[:-3], v1, nan_sp, b"\xfd", b""]
    now_s = 0.0
    for k in range(3000):
        now_s = 0.001 * k
        blob = kinds[k % len(kinds)] if k % 3 else bytes(
            rng.randrange(256) for _ in range(rng.randrange(1, 300)))
        node.receive_gcs(blob, now_s)
        node.receive_companion(blob, now_s)
        node.receive_air(blob, 0, now_s)  # not even an envelope
        node.receive_air(pack_air(AirPacket(0, 1, 0, blob)), 0, now_s)
        node.receive_air(pack_air(AirPacket(2, 1, 2, wrong_sysid)), 2, now_s)
        out = node.update(now_s, STATES[1])
        assert all(math.isfinite(c) for c in out.command)
    root = FirmwareNode(1, p, Home())
    root.receive_air(pack_air(AirPacket(2, 0, 1, nan_state)), 2, 0.0)
    assert root.take_uplink() == [] and root.counters.rejected_states == 1
    c = node.counters
    assert c.parse.bad_crc > 0 and c.parse.truncated > 0 and c.parse.mavlink1 > 0
    assert c.parse.garbage_runs > 0 and c.bad_envelopes > 0
    assert c.rejected_setpoints > 0 and c.setpoints_applied == 0
    assert c.bad_packets >= c.parse.bad_crc + c.bad_envelopes + c.rejected_setpoints
    # Node 2 has no route toward sysid 4, so those commands are dropped, never applied.
    assert c.dropped_no_route > 0
    # It is still a working node: a valid setpoint is applied and SYS_STATUS reports the mess.
    node.receive_companion(good, now_s + 0.01)
    out = node.update(now_s + 0.01, STATES[1])
    assert out.command == (float(np.float32(0.5)), float(np.float32(0.1)))
    later = node.update(now_s + 1.5, STATES[1])  # a SYS_STATUS is due by then
    status = [m for m in MavCodec(255, 190).parse(b"".join(later.gcs))
              if m.get_type() == "SYS_STATUS"]
    assert status and status[0].errors_comm == min(c.bad_packets, 65535)
    assert 0 < status[0].drop_rate_comm <= 10000
    assert status[0].errors_count2 == c.rejected_setpoints


def test_tree_forms_within_one_period_even_when_the_leader_speaks_last() -> None:
    nodes, radio = _chain()
    for k in (2, 1, 0):  # the far node boots first and finds nobody to talk to
        radio.run(nodes[k].update(0.0, STATES[k]).air, 0.0)
    assert [n.protocol.hop for n in nodes] == [0, 1, 2]
    assert {decode_state(f)[0] for f in nodes[0].take_uplink()} == {1, 2, 3}


def test_root_beacons_only_when_it_has_been_silent() -> None:
    root = FirmwareNode(1, FirmwareParams(), Home())
    boot = root.update(0.0, STATES[0]).air
    assert [(p.next_hop, p.hop) for p in boot] == [(None, 0)]
    beacons = []
    for k in range(1, 10):
        now_s = 0.5 * k
        uplink = encode_state(2, STATES[1], now_s)
        root.receive_air(pack_air(AirPacket(1, 0, 1, uplink)), 1, now_s)  # follower 1 reports
        if k <= 6:  # the leader process sends a setpoint every decision step, then stops
            root.receive_companion(encode_setpoint(2, 0.0, 0.0, 0.0, root.params), now_s)
            assert len(root.flush(now_s).air) == 1
        beacons += [now_s for p in root.update(now_s, STATES[0]).air if p.next_hop is None]
    assert beacons == [4.0]  # first uplink time >= 1.5 periods after the last setpoint
