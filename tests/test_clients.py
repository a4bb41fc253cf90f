"""The standard ground-station clients against one realtime flight, as a user attaches them:
a plain pymavlink ``udpin`` station on the aggregate, dronekit on one vehicle's TCP endpoint,
MAVSDK (with its bundled ``mavsdk_server``) on another's UDP endpoint; every endpoint's stream
checked with pymavlink's ``mavloss.py``. ``-s`` prints each client's transcript and times.

One flight serves the module (a fixture); the tests run in order on it, the last one after it.
"""

from __future__ import annotations

import asyncio
import math
import re
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import dronekit
import pytest
from endpoints import free_endpoint_base
from mavsdk import System
from mavsdk.telemetry import FlightMode
from pymavlink import mavutil

from follower_firmware.keys import new_key
from follower_firmware.params import PARAM_ORDER
from leader_brain.sitl.flight import Flight, FlightSpec, fly
from swarm_sitl.model.config import load_scenario
from swarm_sitl.processes.gcs_router import tcp_port, udp_port
from swarm_sitl.processes.launcher import free_udp_ports

pytestmark = pytest.mark.slow
FLIGHT_S = 90.0
"""simulation seconds (realtime, 1x): long enough for every client on a loaded machine"""
MAVLOSS = Path(sys.executable).with_name("mavloss.py")
WIND = ("noise.wind_x_mps=1.5", "noise.wind_y_mps=-2.0")
"""the flight's steady wind: 2.5 m/s towards the east-south-east, i.e. from bearing -36.87
degrees (north-west by north), which is what WIND's ``direction`` says (where it comes from)"""
WIND_FROM_DEG, WIND_MPS = -36.87, 2.5


class Recorder:
    """A pymavlink connection read in a thread for the whole flight, logged to a tlog."""

    def __init__(self, url: str, tlog: Path) -> None:
        self.tlog = tlog
        self.conn = _connect(url)
        # written here: pymavlink's own logfile skips what its UDP reader parses
        self.log = open(tlog, "wb")  # noqa: SIM115 - closed in close()
        self.messages: list[tuple[float, object]] = []
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is not None and msg.get_type() != "BAD_DATA":
                self.log.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())
                with self.lock:
                    self.messages.append((time.monotonic(), msg))

    def seen(self, kind: str, since: float = 0.0) -> list:
        """The messages of type ``kind`` received after monotonic time ``since``."""
        with self.lock:
            return [m for t, m in self.messages if t >= since and m.get_type() == kind]

    def close(self) -> None:
        """Stop reading and close the log."""
        self.stop.set()
        self.thread.join(5)
        self.conn.close()
        self.log.close()


def _connect(url: str, timeout_s: float = 60.0) -> mavutil.mavfile:
    """A pymavlink connection; a TCP endpoint is retried until the router listens."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return mavutil.mavlink_connection(url, source_system=255, source_component=190,
                                              retries=0)
        except ConnectionRefusedError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def _wait_tcp(port: int, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), 1.0).close()
            return
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


@dataclass
class Run:
    """The flight the module's tests share."""

    key: bytes
    aggregate: Recorder
    tcp_base: int
    udp_base: int
    endpoints: list[Recorder] = field(default_factory=list)
    out: list[Flight] = field(default_factory=list)
    thread: threading.Thread | None = None


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Run]:
    tmp = tmp_path_factory.mktemp("clients")
    key = new_key(tmp / "swarm.key")
    port = free_udp_ports(1)[0]
    tcp_base = free_endpoint_base(10, socket.SOCK_STREAM)
    udp_base = free_endpoint_base(1)
    aggregate = Recorder(f"udpin:127.0.0.1:{port}", tmp / "aggregate.tlog")
    shared = Run(key, aggregate, tcp_base, udp_base)
    spec = FlightSpec(scenario=load_scenario("keep", WIND), seed=2, controller="slot",
                      clock="realtime", speedup=1.0, duration_s=FLIGHT_S,
                      gcs_url=f"udpout:127.0.0.1:{port}", log_dir=tmp / "run",
                      key_file=tmp / "swarm.key", gcs_tcp_base=tcp_base, gcs_udp_base=udp_base)
    shared.thread = threading.Thread(target=lambda: shared.out.append(fly(spec)), daemon=True)
    shared.thread.start()
    try:
        deadline = time.monotonic() + 60
        while len({m.get_srcSystem() for m in aggregate.seen("HEARTBEAT")}) < 6:
            assert time.monotonic() < deadline, "the six vehicles never all appeared"
            time.sleep(0.2)
        # every vehicle's own streams, recorded for the loss check (MAVSDK has vehicle 3's
        # UDP endpoint: a udpin endpoint streams to one station)
        for sysid in range(1, 7):
            shared.endpoints.append(Recorder(f"tcp:127.0.0.1:{tcp_port(tcp_base, sysid)}",
                                             tmp / f"vehicle{sysid}_tcp.tlog"))
            if sysid != 3:
                rec = Recorder(f"udpout:127.0.0.1:{udp_port(udp_base, sysid)}",
                               tmp / f"vehicle{sysid}_udp.tlog")
                rec.conn.mav.heartbeat_send(6, 8, 0, 0, 0)  # the endpoint answers who spoke
                shared.endpoints.append(rec)
        yield shared
    finally:
        shared.thread.join(FLIGHT_S + 120)
        for rec in [aggregate, *shared.endpoints]:
            rec.close()


def test_plain_udpin_station_reaches_every_vehicle_from_one_address(run: Run) -> None:
    agg = run.aggregate
    t0 = time.monotonic()
    # AUTOPILOT_VERSION is sent only when asked: an answer from each proves each request
    # reached its vehicle (the parameters also follow every heartbeat, asked or not)
    for sysid in range(1, 7):
        agg.conn.mav.param_request_list_send(sysid, 1)
        agg.conn.mav.command_long_send(sysid, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                       mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                       0, 0, 0, 0, 0, 0)
    deadline = t0 + 20
    got: dict[int, set[str]] = {}
    versions: set[int] = set()
    while time.monotonic() < deadline:
        got = {}
        for m in agg.seen("PARAM_VALUE", t0):
            got.setdefault(m.get_srcSystem(), set()).add(m.param_id)
        versions = {m.get_srcSystem() for m in agg.seen("AUTOPILOT_VERSION", t0)}
        if len(versions) == 6 and len(got) == 6 and all(
                len(p) == len(PARAM_ORDER) for p in got.values()):
            break
        time.sleep(0.1)
    print(f"\npymavlink udpin: parameters and AUTOPILOT_VERSION of all six in "
          f"{time.monotonic() - t0:.2f} s")
    assert versions == {1, 2, 3, 4, 5, 6}
    assert sorted(got) == [1, 2, 3, 4, 5, 6]
    assert all(p == set(PARAM_ORDER) for p in got.values())


class NotedVehicle(dronekit.Vehicle):
    """A dronekit vehicle that notes who spoke and when, from before its first message."""

    def __init__(self, handler: object) -> None:
        super().__init__(handler)
        self.senders: set[int] = set()
        self.times: dict[str, float] = {}
        self._names: set[str] = set()
        self.add_message_listener("*", self._note)

    def _note(self, _: object, name: str, msg: object) -> None:
        self.senders.add(msg.get_srcSystem())
        if name == "HEARTBEAT":
            self.times.setdefault("heartbeat", time.monotonic())
        if name == "PARAM_VALUE":
            self._names.add(msg.param_id)
            if len(self._names) == len(PARAM_ORDER):
                self.times.setdefault("params", time.monotonic())


def test_dronekit_drives_one_vehicle_per_connection(run: Run) -> None:
    port = tcp_port(run.tcp_base, 2)
    _wait_tcp(port)
    t0 = time.monotonic()
    vehicle = dronekit.connect(f"tcp:127.0.0.1:{port}", wait_ready=False, source_system=254,
                               vehicle_class=NotedVehicle)
    senders, times = vehicle.senders, vehicle.times
    try:
        vehicle.wait_ready(True, timeout=60)
        ready = time.monotonic()
        track = []
        for _ in range(20):
            loc = vehicle.location.global_frame
            track.append((loc.lat, loc.lon))
            time.sleep(0.25)
        steps = [_metres(a, b) for a, b in zip(track, track[1:], strict=False)]
        cmds = vehicle.commands
        m0 = time.monotonic()
        cmds.download()
        cmds.wait_ready(timeout=15)
        mission_s = time.monotonic() - m0
        print(f"\ndronekit: connected and ready in {ready - t0:.2f} s, mode "
              f"{vehicle.mode.name}, {len(vehicle.parameters)} parameters "
              f"{times['params'] - times['heartbeat']:.2f} s after the first heartbeat, "
              f"local {vehicle.location.local_frame}, {vehicle.battery}, {vehicle.wind}, "
              f"mission "
              f"downloaded in {mission_s:.2f} s (home {vehicle.home_location}), "
              f"largest step between 0.25 s samples {max(steps):.1f} m")
        assert senders == {2}  # one vehicle per connection
        assert vehicle.mode.name == "GUIDED"
        assert len(vehicle.parameters) == len(PARAM_ORDER)
        assert times["params"] - times["heartbeat"] < 0.5
        assert max(steps) < 15.0  # one aircraft at ~15 m/s, not six interleaved
        assert len(set(track)) > 5
        assert vehicle.location.local_frame.north is not None
        assert 10.0 < vehicle.battery.voltage < 13.0
        assert vehicle.ekf_ok and vehicle.is_armable  # EKF_STATUS_REPORT, a 3D fix, booted
        assert vehicle.home_location is not None and cmds.count == 0  # home alone
        wind = vehicle.wind  # the scenario's steady wind, as WIND reports it
        assert wind is not None
        assert wind.wind_speed == pytest.approx(WIND_MPS, abs=0.01)
        assert wind.wind_direction == pytest.approx(WIND_FROM_DEG, abs=0.05)
    finally:
        vehicle.close()


def _metres(a: tuple[float, float], b: tuple[float, float]) -> float:
    dn = math.radians(b[0] - a[0]) * 6_371_000
    de = math.radians(b[1] - a[1]) * 6_371_000 * math.cos(math.radians(a[0]))
    return math.hypot(dn, de)


def test_mavsdk_sees_its_vehicle_healthy_with_parameters_and_mission(run: Run) -> None:
    sysid = 3
    lines: list[str] = []

    async def session() -> None:
        drone = System(port=free_udp_ports(1)[0])
        t0 = time.monotonic()
        await drone.connect(system_address=f"udpout://127.0.0.1:{udp_port(run.udp_base, sysid)}")
        async for state in drone.core.connection_state():
            if state.is_connected:
                break
        lines.append(f"connected in {time.monotonic() - t0:.2f} s")
        async for health in drone.telemetry.health():
            if health.is_armable:
                break
        async for ok in drone.telemetry.health_all_ok():
            assert ok
            break
        async for mode in drone.telemetry.flight_mode():
            lines.append(f"flight mode {mode}")
            # what MAVSDK makes of ArduPlane's GUIDED: its plane table has a Guided mode, but
            # its Telemetry API has no name for it (docs/ground-station.md, "Mode names")
            assert mode == FlightMode.UNKNOWN
            break
        async for pos in drone.telemetry.position():
            lines.append(f"position {pos.latitude_deg:.6f} {pos.longitude_deg:.6f} "
                         f"{pos.relative_altitude_m:.1f} m")
            assert abs(pos.relative_altitude_m - 100.0) < 1.0
            break
        async for ned in drone.telemetry.position_velocity_ned():
            lines.append(f"NED north {ned.position.north_m:.1f} m")
            break
        p0 = time.monotonic()
        params = await drone.param.get_all_params()
        lines.append(f"{len(params.float_params)} parameters in {time.monotonic() - p0:.2f} s")
        assert {p.name for p in params.float_params} == set(PARAM_ORDER)
        m0 = time.monotonic()
        mission = await drone.mission_raw.download_mission()
        fence = await drone.mission_raw.download_geofence()
        rally = await drone.mission_raw.download_rallypoints()
        lines.append(f"mission {len(mission)} item(s), fence {len(fence)}, rally {len(rally)} "
                     f"in {time.monotonic() - m0:.2f} s")
        assert len(mission) == 1 and mission[0].seq == 0 and mission[0].command == 16
        assert fence == [] and rally == []

    asyncio.run(asyncio.wait_for(session(), 120))
    print("\nMAVSDK: " + "; ".join(lines))


def test_unsigned_write_refused_signed_write_accepted(run: Run) -> None:
    agg, sysid = run.aggregate, 4
    t0 = time.monotonic()
    agg.conn.mav.param_set_send(sysid, 1, b"TELEM_HZ", 5.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    refused = _answer(agg, sysid, t0)
    texts = [m.text for m in agg.seen("STATUSTEXT", t0) if m.get_srcSystem() == sysid]
    assert refused == pytest.approx(4.0)
    assert any("unsigned" in t for t in texts), texts
    agg.conn.setup_signing(run.key, sign_outgoing=True, link_id=7)
    try:
        t1 = time.monotonic()
        agg.conn.mav.param_set_send(sysid, 1, b"TELEM_HZ", 5.0,
                                    mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        assert _answer(agg, sysid, t1, want=5.0) == pytest.approx(5.0)
        agg.conn.mav.param_set_send(sysid, 1, b"TELEM_HZ", 4.0,
                                    mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        assert _answer(agg, sysid, time.monotonic() - 0.01, want=4.0) == pytest.approx(4.0)
    finally:
        agg.conn.disable_signing()
    print(f"\nwrites: unsigned refused ({texts[-1]!r}), signed accepted")


def _answer(rec: Recorder, sysid: int, since: float, want: float | None = None) -> float:
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        values = [m.param_value for m in rec.seen("PARAM_VALUE", since)
                  if m.get_srcSystem() == sysid and m.param_id == "TELEM_HZ"]
        if values and (want is None or any(abs(v - want) < 1e-6 for v in values)):
            return values[-1] if want is None else want
        time.sleep(0.05)
    raise AssertionError(f"no PARAM_VALUE TELEM_HZ from vehicle {sysid}")


def test_no_frame_lost_on_the_aggregate_and_every_vehicle_endpoint(run: Run) -> None:
    assert run.thread is not None
    run.thread.join(FLIGHT_S + 120)
    assert run.out and run.out[0].result.ok, run.out and run.out[0].result.message
    for rec in [run.aggregate, *run.endpoints]:
        rec.close()
        loss = subprocess.run([sys.executable, str(MAVLOSS), str(rec.tlog)],
                              capture_output=True, text=True, check=True, timeout=120).stdout
        print(f"\nmavloss {rec.tlog.name}: {loss.strip().splitlines()[-1]}")
        assert re.search(r"Total: [1-9]\d+ packets, 0 lost 0.0%", loss), loss
