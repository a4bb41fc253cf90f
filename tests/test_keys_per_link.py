"""Keys per link: each UAV signs with the key it shares with the leader alone, the ground
station has its own, and relays carry the others' frames without their keys.

The attacker of the captured-key tests holds everything a captured follower holds: UAV 2's
link key and the ground key (followers check ground-station writes with it).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from follower_firmware.keys import (
    link_key_path,
    load_or_create_set,
    read_key,
    signing_for,
)
from follower_firmware.link import AIR_LINK, COMPANION_LINK, GCS_LINK, MavCodec, Signing, mavlink
from follower_firmware.messages import (
    LEADER_COMPID,
    AirPacket,
    decode_state,
    pack_air,
    setpoint_message,
    state_message,
)
from follower_firmware.node import FirmwareNode
from follower_firmware.params import FirmwareParams, Home
from leader_brain.cli import main

CHAIN = {0: (1,), 1: (0, 2), 2: (1,)}
"""leader's vehicle (sysid 1) - UAV 2 - UAV 3: UAV 3 is out of the leader's range"""
STATES = [np.array([0.0, 20.0 * k, math.pi / 2, 0.0, 15.0, 0.0]) for k in range(3)]


@pytest.fixture()
def key_set(tmp_path: Path) -> Path:
    path = tmp_path / "swarm.key"
    load_or_create_set(path)
    return path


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


def _chain(key_set: Path) -> tuple[list[FirmwareNode], Radio]:
    nodes = [FirmwareNode(k + 1, FirmwareParams(), Home(),
                          signing_for(key_set, f"vehicle{k + 1}", AIR_LINK)) for k in range(3)]
    return nodes, Radio(nodes)


def _leader(key_set: Path) -> MavCodec:
    return MavCodec(1, LEADER_COMPID, signing=signing_for(key_set, "leader", COMPANION_LINK))


def _setpoint(target: int, time_ms: int) -> mavlink.MAVLink_message:
    return setpoint_message(target, 0.9, -0.2, 0.0, FirmwareParams(), time_boot_ms=time_ms)


def test_swarm_key_new_issues_a_set_each_key_distinct(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture) -> None:
    path = tmp_path / "swarm.key"
    assert main(["key", "new", "--key-file", str(path)]) == 0
    out = capsys.readouterr().out
    keys = {read_key(path)} | {read_key(link_key_path(path, n)) for n in range(1, 7)}
    assert len(keys) == 7 and all(k.hex() not in out for k in keys)
    assert all(link_key_path(path, n).stat().st_mode & 0o777 == 0o600 for n in range(1, 7))
    old3, old4 = read_key(link_key_path(path, 3)), read_key(link_key_path(path, 4))
    assert main(["key", "rotate", "--only", "uav3", "--key-file", str(path)]) == 0
    assert read_key(link_key_path(path, 3)) != old3  # a captured UAV 3's key is revoked...
    assert read_key(link_key_path(path, 4)) == old4  # ...and nobody else needs a new one
    assert main(["key", "rotate", "--key-file", str(path)]) == 0
    assert read_key(link_key_path(path, 4)) != old4


def test_relays_carry_the_others_frames_without_their_keys(key_set: Path) -> None:
    nodes, radio = _chain(key_set)
    for k in range(3):  # learn hops and routes
        radio.step(0.5 * k)
    # UAV 3's state reached the leader's vehicle through UAV 2, which cannot check it...
    inbox = nodes[0].take_uplink()
    assert {decode_state(f)[0] for f in inbox} == {1, 2, 3}
    leader = _leader(key_set)
    states = [m for f in inbox for m in leader.parse(f) if m.get_type() == "ODOMETRY"]
    assert {m.get_srcSystem() for m in states} == {1, 2, 3}  # ...and the leader can
    assert leader.stats.bad_packets == 0
    # the leader's setpoint for UAV 3, signed with UAV 3's key, relayed by 1 and 2
    frame = leader.encode(_setpoint(3, 1000), to=3)
    nodes[0].receive_companion(frame, 1.1)
    radio.run(nodes[0].flush(1.1).air, 1.1)
    assert nodes[1].counters.relayed_down == 1 and nodes[1].counters.setpoints_applied == 0
    assert nodes[2].counters.setpoints_applied == 1
    assert all(n.counters.parse.bad_signature == 0 for n in nodes)


def test_a_captured_follower_key_steers_no_other_aircraft(key_set: Path) -> None:
    nodes, radio = _chain(key_set)
    for k in range(3):
        radio.step(0.5 * k)
    captured = read_key(link_key_path(key_set, 2))
    as_leader = MavCodec(1, LEADER_COMPID, signing=Signing(captured, COMPANION_LINK))
    for target, node in ((1, nodes[0]), (3, nodes[2])):
        frame = as_leader.encode(_setpoint(target, 5000))
        node.receive_air(pack_air(AirPacket(1, node.index, 1, frame)), 1, 2.0)
        node.receive_gcs(frame, 2.0)  # also through the ground-station port
        if target == 1:
            node.receive_companion(frame, 2.0)
        assert node.counters.setpoints_applied == 0, target
        assert node.counters.parse.bad_signature >= 2
    # the captured aircraft itself is steered, as it would be by anyone holding it
    nodes[1].receive_air(pack_air(AirPacket(0, 1, 0, as_leader.encode(_setpoint(2, 5000)))),
                         0, 2.0)
    assert nodes[1].counters.setpoints_applied == 1
    # it cannot speak for another follower to the leader either
    as_uav3 = MavCodec(3, 1, signing=Signing(captured, AIR_LINK))
    leader = _leader(key_set)
    assert leader.parse(as_uav3.encode(state_message(STATES[2], 2.0, 100.0))) == []
    assert leader.stats.bad_signature == 1


def test_a_ground_key_writes_parameters_but_sends_no_setpoints(key_set: Path) -> None:
    nodes, _ = _chain(key_set)
    ground = read_key(key_set)  # what MAVProxy's signing key PASSPHRASE holds
    gcs = MavCodec(255, 190, signing=Signing(ground, GCS_LINK))
    node = nodes[2]
    node.receive_gcs(gcs.encode(mavlink.MAVLink_param_set_message(
        3, 1, b"FS_SHORT_S", 2.5, mavlink.MAV_PARAM_TYPE_REAL32)), 0.0)
    assert node.params.fs_short_s == 2.5
    node.receive_gcs(gcs.encode(_setpoint(3, 100)), 0.0)
    assert node.counters.setpoints_applied == 0 and node.counters.refused_source == 1
    # nor posing as the leader: the leader's ids take the link key only
    posing = MavCodec(1, LEADER_COMPID, signing=Signing(ground, GCS_LINK))
    node.receive_gcs(posing.encode(_setpoint(3, 200)), 0.0)
    assert node.counters.setpoints_applied == 0
    # the telemetry it sends a ground station is signed with the ground key
    reader = MavCodec(255, 190, signing=Signing(ground, GCS_LINK))
    assert reader.parse(b"".join(node.update(0.0, STATES[2]).gcs))
    assert reader.stats.bad_packets == 0
