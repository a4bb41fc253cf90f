"""The ``tcp:HOST:PORT`` link as ``swarm fly`` uses it: a client of an autopilot's (or
MAVProxy's) TCP server, framed so each read holds whole frames, signed both ways; and the
errors a user meets: nobody listening, the server going away, a silent server."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import pytest

from follower_firmware.framing import FramedLink
from follower_firmware.link import (
    COMPANION_LINK,
    LinkError,
    LinkTimeout,
    MavCodec,
    Signing,
    TcpLink,
    is_signed,
    mavlink,
    open_link,
)

KEY = bytes(range(32))


@pytest.fixture
def server() -> Iterator[socket.socket]:
    """A listening TCP socket on the loopback, standing in for the vehicle's server."""
    srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    srv.settimeout(5.0)
    yield srv
    srv.close()


def _connect(srv: socket.socket) -> tuple[FramedLink, socket.socket]:
    link = open_link(f"tcp:127.0.0.1:{srv.getsockname()[1]}")
    assert isinstance(link, TcpLink)
    conn, _ = srv.accept()
    conn.settimeout(5.0)
    return FramedLink(link), conn


def _heartbeat(codec: MavCodec) -> bytes:
    return codec.encode(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_ACTIVE, 3))


def test_signed_frames_cross_both_ways_even_split_across_reads(server: socket.socket) -> None:
    link, conn = _connect(server)
    leader = MavCodec(1, 191, signing=Signing(KEY, COMPANION_LINK))
    vehicle = MavCodec(1, 1, signing=Signing(KEY, COMPANION_LINK))
    try:
        # leader -> vehicle: three signed frames in one write
        link.send(b"".join(_heartbeat(leader) for _ in range(3)))
        got: list[mavlink.MAVLink_message] = []
        data = b""
        while len(got) < 3:
            data += conn.recv(4096)
            got = vehicle.parse(data)
        assert [m.get_type() for m in got] == ["HEARTBEAT"] * 3
        assert all(is_signed(m) and m.get_srcComponent() == 191 for m in got)
        # vehicle -> leader: a frame cut in two TCP segments comes out whole, in one read
        frame = vehicle.encode(mavlink.MAVLink_attitude_message(1000, 0.1, 0.0, 1.5, 0, 0, 0))
        conn.sendall(frame[:7])
        time.sleep(0.05)
        conn.sendall(frame[7:] + _heartbeat(vehicle))
        back: list[mavlink.MAVLink_message] = []
        while len(back) < 2:
            back += leader.parse(link.recv(2.0))
        assert [m.get_type() for m in back] == ["ATTITUDE", "HEARTBEAT"]
        assert all(is_signed(m) for m in back) and back[0].yaw == pytest.approx(1.5)
        assert leader.stats.bad_packets == 0 and leader.stats.frames_ok == 2
        # a frame signed with another key is refused, not delivered
        stranger = MavCodec(1, 1, signing=Signing(bytes(32), COMPANION_LINK))
        conn.sendall(_heartbeat(stranger))
        assert leader.parse(link.recv(2.0)) == []
        assert leader.stats.bad_signature == 1
    finally:
        link.close()
        conn.close()


def test_nobody_listening_is_refused_at_once(server: socket.socket) -> None:
    port = server.getsockname()[1]
    server.close()  # the port is free again: nothing listens there
    start = time.monotonic()
    with pytest.raises(ConnectionRefusedError):
        open_link(f"tcp:127.0.0.1:{port}")
    assert time.monotonic() - start < 2.0


def test_a_silent_server_times_out_with_the_links_timeout(server: socket.socket) -> None:
    link, conn = _connect(server)
    try:
        start = time.monotonic()
        with pytest.raises(LinkTimeout):
            link.recv(0.2)
        assert 0.15 <= time.monotonic() - start < 2.0
        conn.sendall(_heartbeat(MavCodec(1, 1)))  # the link still works after a timeout
        assert MavCodec(1, 191).parse(link.recv(2.0))[0].get_type() == "HEARTBEAT"
    finally:
        link.close()
        conn.close()


def test_the_server_closing_the_connection_is_a_link_error_naming_the_url(
        server: socket.socket) -> None:
    link, conn = _connect(server)
    url = f"tcp:127.0.0.1:{server.getsockname()[1]}"
    conn.sendall(_heartbeat(MavCodec(1, 1)))
    conn.close()
    try:
        # what arrived before the close is still delivered, then the close is reported
        assert MavCodec(1, 191).parse(link.recv(2.0))[0].get_type() == "HEARTBEAT"
        start = time.monotonic()
        with pytest.raises(LinkError, match=f"{url}: the peer closed the connection"):
            link.recv(5.0)
        assert time.monotonic() - start < 1.0  # at once, not after the timeout
    finally:
        link.close()
    link.close()  # closing twice is safe
