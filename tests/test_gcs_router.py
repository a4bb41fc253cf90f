"""The ground-station router's routing: the target read from a frame's bytes is the target
pymavlink decodes, and a TCP stream is cut into whole frames; in a companion run it keeps
each vehicle's tlog."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from follower_firmware.link import MavCodec, TlogLink, mavlink
from swarm_sitl.model.config import Scenario, scenario_to_dict
from swarm_sitl.model.scenario import episode_to_dict, sitl_episode
from swarm_sitl.processes.gcs_router import _TARGET_AT, split_frames, targets_of
from swarm_sitl.processes.launcher import free_udp_ports
from swarm_sitl.processes.run_config import RunConfig, new_token


def test_every_targeted_message_routes_as_pymavlink_reads_its_target() -> None:
    codec = MavCodec(255, 190)
    assert len(_TARGET_AT) > 50  # the dialect's messages with a target_system
    samples = [
        mavlink.MAVLink_param_set_message(3, 1, b"TELEM_HZ", 5.0, 9),
        mavlink.MAVLink_param_request_read_message(6, 1, b"", 2),
        mavlink.MAVLink_command_long_message(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_int_message(5, 1, 0, 176, 0, 0, 0, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_mission_request_int_message(4, 1, 0, 0),
        mavlink.MAVLink_file_transfer_protocol_message(0, 1, 0, [0] * 251),
        mavlink.MAVLink_set_attitude_target_message(0, 6, 1, 134, [1, 0, 0, 0], 0, 0, 0, 0.5),
    ]
    for msg in samples:
        frame = codec.encode(msg)
        decoded = codec.parse(frame)[0]
        assert targets_of(frame, 6) == {decoded.target_system - 1}, msg.get_type()
    # no target, target 0, garbage: every vehicle; another system: none
    assert targets_of(codec.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)), 6) \
        == set(range(6))
    assert targets_of(codec.encode(mavlink.MAVLink_param_request_list_message(0, 0)), 6) \
        == set(range(6))
    assert targets_of(b"\x00garbage", 6) == set(range(6))
    assert targets_of(codec.encode(mavlink.MAVLink_param_request_list_message(9, 1)), 6) == set()
    two = codec.encode(mavlink.MAVLink_param_request_list_message(2, 1)) + codec.encode(
        mavlink.MAVLink_param_request_list_message(5, 1))
    assert targets_of(two, 6) == {1, 4}


def test_a_stream_is_cut_into_whole_frames_and_the_garbage_between() -> None:
    codec = MavCodec(255, 190)
    a = codec.encode(mavlink.MAVLink_param_request_list_message(2, 1))
    b = codec.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    buf = bytearray(a + b"junk" + b[:5])
    assert split_frames(buf) == [a, b"junk"]
    assert bytes(buf) == b[:5]  # the start of a frame still arriving
    buf += b[5:]
    assert split_frames(buf) == [b] and not buf


def _companion_settings(sc: Scenario, log_dir: Path, **change: object) -> RunConfig:
    """A companion run's settings with a router on fresh ports (only the router runs)."""
    ports = free_udp_ports(9)
    settings: dict[str, object] = dict(
        scenario=scenario_to_dict(sc), seed=0, episode=episode_to_dict(sitl_episode(sc, 0)),
        clock="realtime", speedup=1.0, duration_s=10.0, radio_port=1,
        vehicle_ports=(2,) * 6, companion_port=3, leader_port=4,
        gcs_url=f"udpout:127.0.0.1:{ports[0]}", log_dir=str(log_dir),
        summary_path=str(log_dir / "summary.json"), autopilot="px4",
        key_file=str(log_dir / "swarm.key"), token=new_token(), companions=True,
        modem_ports=(5,) * 6, companion_radio_ports=(6,) * 6,
        router_port=ports[1], gcs_ports=tuple(ports[2:8]))
    settings.update(change)
    return RunConfig(**settings)  # type: ignore[arg-type]


def _udp_bound(port: int) -> bool:
    """Whether some socket on this host is bound to UDP ``port`` (read from /proc: a probe
    bind would race the router's own)."""
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        if int(line.split()[1].split(":")[1], 16) == port:
            return True
    return False


def _fly_router(cfg: RunConfig, datagrams: list[tuple[int, bytes]]) -> None:
    """Run the router process on ``cfg``, send each (node, datagram) from that vehicle's
    port, wait until the aggregate station has them all, SIGTERM it."""
    log_dir = Path(cfg.log_dir)
    cfg.write(log_dir / "run.json")
    station = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    station.bind(("127.0.0.1", int(cfg.gcs_url.rsplit(":", 1)[1])))
    station.settimeout(0.2)
    socks = {}
    for node in {n for n, _ in datagrams}:
        socks[node] = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        socks[node].bind(("127.0.0.1", cfg.gcs_ports[node]))
    with open(log_dir / "gcs_router.log", "wb") as err:
        proc = subprocess.Popen([sys.executable, "-m", "swarm_sitl.processes.gcs_router",
                                 "--config", str(log_dir / "run.json")], stderr=err)
    heard = bytearray()
    try:
        deadline = time.monotonic() + 20.0
        while not _udp_bound(cfg.router_port):
            assert proc.poll() is None and time.monotonic() < deadline, "router never bound"
            time.sleep(0.05)
        for node, data in datagrams:
            socks[node].sendto(data, ("127.0.0.1", cfg.router_port))
        want = sum(len(d) for _, d in datagrams)
        while len(heard) < want and time.monotonic() < deadline:
            try:
                heard += station.recv(65536)
            except TimeoutError:
                pass
    finally:
        proc.terminate()
        assert proc.wait(10) == 0
        station.close()
        for s in socks.values():
            s.close()


def _read_tlog(path: Path) -> list[tuple[float, bytes]]:
    log = TlogLink(path)
    out = []
    try:
        while True:
            out.append(log.recv_record())
    except EOFError:
        pass
    finally:
        log.close()
    return out


def test_a_companion_run_s_router_logs_what_each_vehicle_sent(keep, tmp_path) -> None:
    """No vehicle process logs in a companion run: the router keeps each vehicle's
    ``vehicleN.tlog`` of what it sent, on the wall clock, for the launcher to merge."""
    cfg = _companion_settings(keep, tmp_path)
    one, three = MavCodec(1, 191), MavCodec(3, 191)
    frames = {
        1: [one.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)),
            one.encode(mavlink.MAVLink_global_position_int_message(
                1000, 473977420, 85455940, 500000, 20000, 150, -20, 5, 9000))],
        3: [three.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)),
            three.encode(mavlink.MAVLink_global_position_int_message(
                1000, 473970000, 85450000, 510000, 21000, 140, -10, 0, 18000)),
            three.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))],
    }
    types = {1: ["HEARTBEAT", "GLOBAL_POSITION_INT"],
             3: ["HEARTBEAT", "GLOBAL_POSITION_INT", "HEARTBEAT"]}
    before = time.time()
    # sysid 1's two frames in one datagram, sysid 3's one a datagram
    _fly_router(cfg, [(0, frames[1][0] + frames[1][1]), (2, frames[3][0]),
                      (2, frames[3][1]), (2, frames[3][2])])
    after = time.time()
    assert sorted(p.name for p in tmp_path.glob("*.tlog")) == \
        [f"vehicle{n}.tlog" for n in range(1, 7)]
    for sysid in range(1, 7):
        path = tmp_path / f"vehicle{sysid}.tlog"
        records = _read_tlog(path)
        assert [frame for _, frame in records] == frames.get(sysid, []), sysid
        stamps = [t for t, _ in records]
        assert stamps == sorted(stamps)
        assert all(before - 0.01 <= t <= after + 0.01 for t in stamps), (before, stamps, after)
        # pymavlink's own reader (what mavlogdump.py uses)
        log = mavutil.mavlink_connection(str(path))
        msgs = []
        while (msg := log.recv_match()) is not None:
            msgs.append(msg)
        log.close()
        assert [(m.get_srcSystem(), m.get_type()) for m in msgs] == \
            [(sysid, kind) for kind in types.get(sysid, [])]
        assert [m._timestamp for m in msgs] == pytest.approx(stamps, abs=1e-6)


def test_the_router_logs_nothing_where_the_vehicle_processes_log(keep, tmp_path) -> None:
    """In a lockstep or native run the vehicle processes write ``vehicleN.tlog``: the router
    must not write them too."""
    cfg = _companion_settings(keep, tmp_path, companions=False, autopilot="native",
                              modem_ports=(), companion_radio_ports=())
    codec = MavCodec(2, 191)
    _fly_router(cfg, [(1, codec.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)))])
    assert not list(tmp_path.glob("*.tlog"))
    assert json.loads((tmp_path / "gcs_router.json").read_text())["from_vehicles"] == 1
