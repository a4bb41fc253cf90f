"""``swarm monitor`` live: a row per vehicle from standard telemetry arriving over UDP."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np

from follower_firmware.messages import setpoint_message
from follower_firmware.node import FirmwareNode
from follower_firmware.params import FirmwareParams, Home
from leader_brain.bridge import mission_from_scenario
from leader_brain.commands.monitor import live
from swarm_sitl.processes.launcher import free_udp_ports


def _telemetry_sender(port: int, stop: threading.Event) -> None:
    nodes = [FirmwareNode(i + 1, FirmwareParams(), Home()) for i in range(6)]
    for node in nodes:  # one setpoint, then a silent leader: the failsafe timeline
        node.apply_setpoint(setpoint_message(node.sysid, 0.0, 0.0, 0.0, node.params), 0.0)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    t = 0.0
    while not stop.is_set():
        for i, node in enumerate(nodes):
            state = np.array([200.0 + 20 * i, -400.0 + 15 * t, np.pi / 2, 0.0, 15.0, 0.0])
            for frame in node.update(t, state).gcs:
                sock.sendto(frame, ("127.0.0.1", port))
        t += 0.25
        time.sleep(0.05)
    sock.close()


def test_live_monitor_shows_every_vehicle(capsys) -> None:
    port = free_udp_ports(1)[0]
    stop = threading.Event()
    sender = threading.Thread(target=_telemetry_sender, args=(port, stop), daemon=True)
    sender.start()
    try:
        live(f"udpin:127.0.0.1:{port}", once=True)
    finally:
        stop.set()
        sender.join(5)
    rows = [line.split() for line in capsys.readouterr().out.splitlines()
            if line.strip()[:1].isdigit()]
    assert [int(r[0]) for r in rows] == [1, 2, 3, 4, 5, 6]
    # their leader fell silent after one setpoint: each shows its failsafe mode from HEARTBEAT
    assert all(r[2] in ("FBWB", "CIRCLE") for r in rows)
    xs = [float(r[3]) for r in rows]
    assert np.allclose(xs, [200.0 + 20 * i for i in range(6)], atol=0.5)
    assert all(abs(float(r[6]) - 90.0) < 1.0 for r in rows)  # heading north, as psi


def test_monitor_shows_the_hop_count_each_firmware_advertises() -> None:
    from follower_firmware.protocol import UNREACHABLE
    from leader_brain.sitl.monitor import SwarmPicture
    from swarm_sitl.model.config import load_scenario

    picture = SwarmPicture(mission_from_scenario(load_scenario("keep")))
    lone = FirmwareNode(3, FirmwareParams(), Home())  # has heard nobody: no path
    heard = FirmwareNode(2, FirmwareParams(), Home())
    heard.protocol.hear(0, 0, now_s=0.0)  # hears the leader (node 0): hop 1
    state = np.array([200.0, -400.0, np.pi / 2, 0.0, 15.0, 0.0])
    for node in (lone, heard):
        for frame in node.update(0.0, state).gcs:
            picture.feed(frame, 0.0)
    assert picture.rows[2].hop == 1
    assert picture.rows[3].hop == UNREACHABLE
