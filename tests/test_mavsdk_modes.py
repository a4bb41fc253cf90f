"""What MAVSDK (3.17.4, its bundled ``mavsdk_server``) names each mode the firmware flies.

MAVSDK's plane table (``to_flight_mode_from_ardupilot_plane_mode`` in
``src/mavsdk/core/flight_mode.cpp``) has GUIDED and FBWB and no CIRCLE, but its Telemetry
API (``TelemetryImpl::telemetry_flight_mode_from_flight_mode`` in
``src/mavsdk/plugins/telemetry/telemetry_impl.cpp``) has a name for neither: all three read
``UNKNOWN``, as a real ArduPlane's would. The test holds MAVSDK to that, so a MAVSDK that
learns the names shows here.
"""

from __future__ import annotations

import asyncio
import math
import threading

import numpy as np
import pytest
from mavsdk import System
from mavsdk.telemetry import FlightMode

from follower_firmware.failsafe import Mode
from follower_firmware.link import Link, LinkTimeout, open_link
from follower_firmware.messages import encode_setpoint
from follower_firmware.node import FirmwareNode
from follower_firmware.params import FirmwareParams, Home
from swarm_sitl.processes.launcher import free_udp_ports

STATE = np.array([200.0, -380.0, math.pi / 2, 0.0, 15.0, 0.0])


def _fly(node: FirmwareNode, link: Link, connected: threading.Event, stop: threading.Event,
         modes: list[Mode]) -> None:
    """The node on a fast clock: GUIDED (held by setpoints) until MAVSDK is connected, then
    silent, so it passes into FBWB and CIRCLE; what MAVSDK sends is answered."""
    now_s = 0.0
    while not stop.is_set():
        now_s += 0.1 if connected.is_set() else 0.025
        if not connected.is_set():
            node.receive_companion(encode_setpoint(
                2, 0.0, 0.0, 0.0, node.params, time_boot_ms=round(now_s * 1000)), now_s)
        for frame in node.update(now_s, STATE).gcs:
            try:
                link.send(frame)
            except ConnectionRefusedError:
                break  # mavsdk_server not listening yet
        try:
            node.receive_gcs(link.recv(0.025), now_s)
            for frame in node.flush(now_s).gcs:
                link.send(frame)
        except (LinkTimeout, ConnectionRefusedError):
            pass  # nothing from MAVSDK in this slice
        modes.append(node.mode)


@pytest.mark.slow
def test_mavsdk_names_guided_fbwb_and_circle_as_its_source_does() -> None:
    port = free_udp_ports(1)[0]
    node = FirmwareNode(2, FirmwareParams(), Home())
    connected, stop = threading.Event(), threading.Event()
    node_modes: list[Mode] = []
    seen: dict[Mode, set[FlightMode]] = {}

    async def session() -> None:
        drone = System(port=free_udp_ports(1)[0])
        await drone.connect(system_address=f"udpin://127.0.0.1:{port}")
        async for state in drone.core.connection_state():
            if state.is_connected:
                break
        async for mode in drone.telemetry.flight_mode():
            # a heartbeat's mode reaches MAVSDK within a frame of the node's change; only a
            # mode the node has held for a while is compared
            recent = node_modes[-8:]
            if recent and all(m == recent[0] for m in recent):
                seen.setdefault(recent[0], set()).add(mode)
            connected.set()
            if len(seen) == 3:
                return

    with open_link(f"udpout:127.0.0.1:{port}") as link:
        flyer = threading.Thread(target=_fly, args=(node, link, connected, stop, node_modes),
                                 daemon=True)
        flyer.start()
        try:
            asyncio.run(asyncio.wait_for(session(), 90))
        finally:
            stop.set()
            flyer.join(5)
    print(f"\nMAVSDK flight modes: {seen}")
    assert seen == {Mode.GUIDED: {FlightMode.UNKNOWN}, Mode.FBWB: {FlightMode.UNKNOWN},
                    Mode.CIRCLE: {FlightMode.UNKNOWN}}
