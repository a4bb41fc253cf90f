"""A real MAVLink ground station on 127.0.0.1 sees the six vehicles; garbage never hurts them."""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
from endpoints import free_endpoint_base
from pymavlink import mavutil
from pymavlink.dialects.v10 import common as mavlink1

from follower_firmware.link import MavCodec, mavlink
from follower_firmware.params import PARAM_ORDER
from leader_brain.sitl.flight import Flight, FlightSpec, fly
from swarm_sitl.model.config import load_scenario
from swarm_sitl.processes.launcher import free_udp_ports


def _fly_in_background(tmp_path, port: int, duration_s: float, udp_base: int = 0
                       ) -> tuple[threading.Thread, list]:
    out: list[Flight] = []
    spec = FlightSpec(scenario=load_scenario("keep"), seed=2, controller="slot",
                      clock="realtime", speedup=4.0, duration_s=duration_s,
                      gcs_url=f"udpout:127.0.0.1:{port}", log_dir=tmp_path,
                      gcs_udp_base=udp_base)
    thread = threading.Thread(target=lambda: out.append(fly(spec)), daemon=True)
    thread.start()
    return thread, out


def test_ground_station_sees_six_moving_vehicles_and_gets_params(tmp_path) -> None:
    port = free_udp_ports(1)[0]
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    thread, out = _fly_in_background(tmp_path, port, 16.0)
    first: dict[int, tuple[int, int]] = {}
    last: dict[int, tuple[int, int]] = {}
    heartbeat_types: dict[int, int] = {}
    params: dict[int, set[str]] = {}
    asked = False
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and thread.is_alive():
        msg = gcs.recv_match(blocking=True, timeout=0.5)
        if msg is None:
            continue
        sysid, kind = msg.get_srcSystem(), msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            first.setdefault(sysid, (msg.lat, msg.lon))
            last[sysid] = (msg.lat, msg.lon)
        elif kind == "HEARTBEAT":
            heartbeat_types[sysid] = msg.type
        elif kind == "PARAM_VALUE":
            params.setdefault(sysid, set()).add(msg.param_id)
        if len(first) == 6 and not asked:
            gcs.mav.param_request_list_send(0, 0)  # to whichever vehicle we last heard
            asked = True
        moving = sum(first[k] != last[k] for k in first)
        if moving == 6 and any(len(p) == len(PARAM_ORDER) for p in params.values()):
            break
    thread.join(60)
    gcs.close()
    assert out and out[0].result.ok, out and out[0].result.message
    assert sorted(first) == [1, 2, 3, 4, 5, 6]
    assert all(t == mavlink.MAV_TYPE_FIXED_WING for t in heartbeat_types.values())
    assert sorted(heartbeat_types) == [1, 2, 3, 4, 5, 6]
    moved = [sysid for sysid in first if first[sysid] != last[sysid]]
    assert sorted(moved) == [1, 2, 3, 4, 5, 6]
    assert any(p == set(PARAM_ORDER) for p in params.values()), params


def _garbage(victim: int) -> dict[str, list[bytes]]:
    """Malformed input of every kind the issue lists, aimed at sysid ``victim``."""
    rng = np.random.default_rng(7)
    gcs = MavCodec(255, 190)
    good = gcs.encode(mavlink.MAVLink_param_request_read_message(victim, 1, b"FS_SHORT_S", -1))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    v1 = mavlink1.MAVLink(None, srcSystem=255, srcComponent=190)
    v1_frame = bytes(mavlink1.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(v1))
    nan_sp = mavlink.MAVLink_set_attitude_target_message(
        0, victim, 1, 134, [0.0, math.nan, 0.0, 0.0], math.nan, 0.0, 0.0, 0.5)
    huge_sp = mavlink.MAVLink_set_attitude_target_message(
        0, victim, 1, 134, [0.0, 1e30, 0.0, 0.0], 0.1, 0.0, 0.0, 0.5)
    inf_sp = mavlink.MAVLink_set_attitude_target_message(
        0, victim, 1, 134, [0.0, 0.1, 0.0, 0.0], math.inf, 0.0, 0.0, 0.5)
    other = mavlink.MAVLink_command_long_message(victim + 1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    return {
        "random": [rng.bytes(int(rng.integers(1, 300))) for _ in range(200)],
        "truncated": [good[:k] for k in range(1, len(good) - 1)],
        "bad_crc": [bytes(bad_crc)] * 20,
        "mavlink1": [v1_frame] * 20,
        "wrong_sysid": [gcs.encode(other) for _ in range(20)],
        "bad_setpoint": [gcs.encode(m) for m in (nan_sp, huge_sp, inf_sp) for _ in range(10)],
    }


def test_flooded_node_keeps_flying_and_counts_everything(tmp_path) -> None:
    victim = 3
    port = free_udp_ports(1)[0]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.5)
    parser = MavCodec(255, 190)
    udp_base = free_endpoint_base(1)
    thread, out = _fly_in_background(tmp_path, port, 24.0, udp_base)
    garbage = _garbage(victim)
    # the victim's own endpoint: what is sent there reaches it whole, whatever it says
    endpoint = ("127.0.0.1", udp_base + victim)
    hello = parser.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    addr = None
    flooded_at = None
    after: list[tuple[int, int]] = []
    deadline = time.monotonic() + 40.0
    while time.monotonic() < deadline and thread.is_alive():
        if addr is None:
            sock.sendto(hello, endpoint)  # a udpin endpoint streams to whoever spoke last
        try:
            data, src = sock.recvfrom(65535)
        except TimeoutError:
            continue
        if src != endpoint:
            continue  # the aggregate: all six from one address
        for msg in parser.parse(data):
            if msg.get_srcSystem() != victim:
                continue
            addr = src
            if flooded_at is not None and msg.get_type() == "GLOBAL_POSITION_INT":
                after.append((msg.lat, msg.lon))
        if addr is not None and flooded_at is None:
            for batch in garbage.values():
                for k, datagram in enumerate(batch):
                    sock.sendto(datagram, addr)
                    if k % 10 == 9:
                        time.sleep(0.002)  # a flood, but not one the kernel's buffer drops
            flooded_at = time.monotonic()
    thread.join(60)
    sock.close()
    assert out and out[0].result.ok, out and out[0].result.message
    assert flooded_at is not None
    assert len(set(after)) > 5  # position kept changing after the flood
    summary = out[0].summary
    counters = summary["vehicles"][str(victim - 1)]
    print(counters)
    assert counters["mavlink1"] >= len(garbage["mavlink1"])
    assert counters["bad_crc"] >= len(garbage["bad_crc"])
    assert counters["truncated"] >= 1 and counters["garbage_runs"] >= len(garbage["random"]) // 2
    # unsigned, so refused before their values are looked at
    assert counters["refused_unsigned"] >= len(garbage["bad_setpoint"])
    assert counters["dropped_wrong_sysid"] >= len(garbage["wrong_sysid"])
    assert summary["bad_packets"] >= counters["bad_packets"] > 200
    assert summary["collisions"] == 0 and summary["comm_failures"] == 0


def test_plain_udpin_station_gets_every_vehicles_parameters_in_lockstep(tmp_path) -> None:
    """A station that answers whoever sent last reaches each vehicle it asks, in lockstep."""
    port = free_udp_ports(1)[0]
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    out: list[Flight] = []
    spec = FlightSpec(scenario=load_scenario("keep"), seed=2, controller="slot",
                      clock="lockstep", duration_s=30.0, gcs_url=f"udpout:127.0.0.1:{port}",
                      log_dir=tmp_path)
    thread = threading.Thread(target=lambda: out.append(fly(spec)), daemon=True)
    thread.start()
    asked: set[int] = set()
    params: dict[int, set[str]] = {}
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and thread.is_alive():
        msg = gcs.recv_match(blocking=True, timeout=0.5)
        if msg is None:
            continue
        sysid = msg.get_srcSystem()
        if msg.get_type() == "HEARTBEAT" and sysid not in asked:
            gcs.mav.param_request_list_send(sysid, 1)  # to the vehicle just heard
            asked.add(sysid)
        elif msg.get_type() == "PARAM_VALUE":
            params.setdefault(sysid, set()).add(msg.param_id)
    thread.join(60)
    gcs.close()
    assert out and out[0].result.ok, out and out[0].result.message
    assert sorted(params) == [1, 2, 3, 4, 5, 6]
    assert all(p == set(PARAM_ORDER) for p in params.values()), params
