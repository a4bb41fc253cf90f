"""Floods: junk on the radio's port, and unsigned reads at the vehicles' ground-station port,
must not change a lockstep flight nor drown a vehicle (docs/security.md)."""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from endpoints import free_endpoint_base
from test_radio_process import Fleet, run_config

from follower_firmware.gcs import READ_BURST_FRAMES, READ_FRAMES_PER_S
from follower_firmware.link import LinkTimeout, MavCodec, mavlink
from follower_firmware.node import FirmwareNode
from follower_firmware.params import PARAM_ORDER, FirmwareParams, Home
from follower_firmware.swarm import NUM_UAVS
from follower_firmware.telemetry import NodeCounters
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import load_scenario
from swarm_sitl.processes import wire
from swarm_sitl.processes.gcs_router import udp_port
from swarm_sitl.processes.launcher import Launcher
from swarm_sitl.processes.radio import Radio
from swarm_sitl.processes.vehicle import GCS_POLL_LIMIT, Vehicle

GCS = "udpout:127.0.0.1:9"


def test_lockstep_asks_again_for_a_reply_that_was_lost(tmp_path: Path) -> None:
    """One vehicle's reply never reaches the radio (a full socket buffer drops it): the
    radio asks again with the same number and flies on, instead of calling it hung."""
    cfg = run_config(tmp_path, [], "lockstep", duration_s=2.0)
    cfg = dataclasses.replace(cfg, reply_timeout_s=3.0)
    radio = Radio(cfg)
    states = cfg.load_episode().setup.state[0].astype(float)
    fleet = Fleet(cfg)
    seen: dict[int, list[int]] = {}

    def serve(node: int, msg: wire.Message) -> None:
        if msg.kind not in (wire.STEP, wire.SUB, wire.ROUND):
            return
        seen.setdefault(node, []).append(msg.seq)
        if node == 2 and msg.tick == 3 and seen[node].count(msg.seq) == 1:
            return  # the first answer to this request is lost
        fleet.send(node, wire.reply_msg(msg.tick, node, states[node], [], msg.seq))
        if node == 2 and msg.tick == 3:  # and a late copy of an older answer comes too
            fleet.send(node, wire.reply_msg(msg.tick, node, states[node], [], msg.seq - 1))

    fleet.start(serve, lambda: None)
    try:
        radio.wait_ready()
        radio.run_lockstep()
    finally:
        fleet.close()
        radio.chan.close()
    assert not radio.lost and radio.judge.steps == 4
    assert radio.resent >= 1


def test_a_full_parameter_list_flood_is_answered_at_a_bounded_rate() -> None:
    node = FirmwareNode(3, FirmwareParams(), Home())
    gcs = MavCodec(255, 190)
    ask = gcs.encode(mavlink.MAVLink_param_request_list_message(3, 1))
    node.update(0.0, np.array([0.0, 0.0, 0.0, 0.0, 15.0, 0.0]))
    node.flush(0.0)
    for _ in range(10_000):  # 10 k requests within one instant
        node.receive_gcs(ask, 1.0)
    answers = [f for f in node.flush(1.0).gcs if int.from_bytes(f[7:10], "little")
               == mavlink.MAVLINK_MSG_ID_PARAM_VALUE]
    assert len(answers) <= READ_BURST_FRAMES
    assert len(answers) >= len(PARAM_ORDER)  # the first list is still answered whole
    assert node.counters.reads_throttled >= 10_000 - 2
    for k in range(1, 11):  # a second later the budget holds ten lists again
        node.receive_gcs(ask, 2.0 + k * len(PARAM_ORDER) / READ_FRAMES_PER_S)
    assert len(node.flush(3.0).gcs) >= 10 * len(PARAM_ORDER)


class _Endless:
    """A ground-station link that always has another datagram."""

    def __init__(self, datagram: bytes) -> None:
        self.datagram = datagram
        self.reads = 0

    def recv(self, timeout_s: float) -> bytes:
        self.reads += 1
        if self.reads > 100 * GCS_POLL_LIMIT:
            raise LinkTimeout("the poll never ended: the vehicle drowned")
        return self.datagram


def test_a_vehicle_poll_does_bounded_work_under_a_flood() -> None:
    heard: list[bytes] = []
    stub = SimpleNamespace(gcs=_Endless(b"\xfd" + bytes(63)), gcs_errors=0,
                           fw=SimpleNamespace(receive_gcs=lambda d, t: heard.append(d)))
    Vehicle.poll_gcs(stub, 0.0)  # type: ignore[arg-type]
    assert len(heard) == GCS_POLL_LIMIT


def test_every_parse_counter_is_in_the_summary_by_name() -> None:
    summary = NodeCounters().summary()
    for name in ("bad_header", "unknown_msgid", "bad_crc", "truncated", "reads_throttled"):
        assert name in summary, name


FLOOD = """
import os, socket, sys, time
port, seconds = int(sys.argv[1]), float(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
junk, end, n = os.urandom(64), time.monotonic() + seconds, 0
while time.monotonic() < end:
    for _ in range(1000):
        try:
            s.sendto(junk, ("127.0.0.1", port))
        except OSError:
            pass
    n += 1000
print(n / seconds)
"""


@pytest.mark.slow
def test_a_junk_flood_of_the_radio_port_changes_no_lockstep_flight(tmp_path: Path) -> None:
    sc = load_scenario("keep")
    spec = FlightSpec(scenario=sc, seed=2, controller="slot", gcs_url=GCS, duration_s=20.0,
                      log_dir=tmp_path / "calm", reply_timeout_s=4.0)
    calm = fly(spec)
    floods: list[subprocess.Popen[bytes]] = []

    def flood(launcher: Launcher) -> None:
        if not floods:
            floods.append(subprocess.Popen(
                [sys.executable, "-c", FLOOD, str(launcher.cfg.radio_port), "60"],
                stdout=subprocess.PIPE))

    try:
        flooded = fly(dataclasses.replace(spec, log_dir=tmp_path / "flood"),
                      on_tick=flood)
    finally:
        for proc in floods:
            proc.kill()
            proc.wait()
    assert calm.summary is not None and flooded.summary is not None
    assert flooded.summary["lost"] == [] and flooded.summary["steps"] == calm.summary["steps"]
    assert np.array_equal(np.load(calm.tracks_path), np.load(flooded.tracks_path))
    assert flooded.summary["radio"]["foreign_datagrams"] > 1000  # the flood did arrive


@pytest.mark.slow
def test_a_junk_flood_of_the_ground_station_ports_changes_no_lockstep_flight(
        tmp_path: Path) -> None:
    """Junk on the ground-station router's two kinds of open port: the one the vehicles send
    to (an outsider's datagrams are dropped and counted) and vehicle 3's own UDP endpoint
    (open to any station; what is not a frame goes to the vehicle to be counted). Neither
    may change the flight."""
    sc = load_scenario("keep")
    spec = FlightSpec(scenario=sc, seed=2, controller="slot", gcs_url=GCS, duration_s=20.0,
                      log_dir=tmp_path / "calm", reply_timeout_s=4.0,
                      gcs_udp_base=free_endpoint_base(1))
    calm = fly(spec)
    floods: list[subprocess.Popen[bytes]] = []

    def flood(launcher: Launcher) -> None:
        if not floods:
            for port in (launcher.cfg.router_port, udp_port(launcher.cfg.gcs_udp_base, 3)):
                floods.append(subprocess.Popen([sys.executable, "-c", FLOOD, str(port), "60"],
                                               stdout=subprocess.PIPE))

    try:
        flooded = fly(dataclasses.replace(spec, log_dir=tmp_path / "flood"), on_tick=flood)
    finally:
        for proc in floods:
            proc.kill()
            proc.wait()
    assert calm.summary is not None and flooded.summary is not None
    assert flooded.summary["lost"] == [] and flooded.summary["steps"] == calm.summary["steps"]
    assert np.array_equal(np.load(calm.tracks_path), np.load(flooded.tracks_path))
    router = json.loads((flooded.log_dir / "gcs_router.json").read_text())
    assert router["foreign"] > 1000 and router["from_endpoints"] > 1000  # the flood arrived


def test_a_flood_costs_a_receive_per_datagram_and_no_wake_up() -> None:
    """:meth:`Channel.drain` takes all that waits at once, junk counted, the run's kept."""
    token = os.urandom(wire.TOKEN_BYTES)
    chan = wire.Channel(token, ("127.0.0.1", 0), 1 << 20)
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        addr = chan.sock.getsockname()
        for _ in range(500):
            out.sendto(os.urandom(64), addr)
        out.sendto(token + wire.hello_msg(NUM_UAVS - 1), addr)
        got = chan.drain()
        assert [m.kind for m, _ in got] == [wire.HELLO]
        assert chan.stats.foreign == 500
        assert chan.drain() == []  # nothing waits: returns at once
    finally:
        out.close()
        chan.close()
