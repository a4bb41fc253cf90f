"""Internal channels nobody outside the run can use and sockets nobody can steal
(docs/design.md, "The threat model"; the leader's refusals are in test_sitl_leader.py)."""

from __future__ import annotations

import socket
import time

import pytest

from follower_firmware.link import MAX_DATAGRAM_BYTES, LinkTimeout, open_link
from swarm_sitl.processes import wire
from swarm_sitl.processes.launcher import free_udp_ports

TOKEN = bytes(range(16))


def _raw() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def test_internal_datagrams_without_the_run_token_are_dropped_and_counted() -> None:
    port = free_udp_ports(1)[0]
    chan = wire.Channel(TOKEN, ("127.0.0.1", port), 1 << 16)
    friend, stranger = wire.Channel(TOKEN, ("127.0.0.1", 0), 1 << 16), _raw()
    try:
        stranger.sendto(wire.finish_msg(), ("127.0.0.1", port))  # the 1-byte 'F'
        stranger.sendto(bytes(16) + wire.finish_msg(), ("127.0.0.1", port))
        friend.send(b"\xff garbage", ("127.0.0.1", port))
        friend.send(wire.hello_msg(3), ("127.0.0.1", port))
        got = [chan.receive() for _ in range(4)]
        assert got[:3] == [None, None, None]
        assert got[3] is not None and got[3][0] == wire.Message(wire.HELLO, node=3)
        assert (chan.stats.foreign, chan.stats.malformed, chan.stats.total) == (2, 1, 3)
    finally:
        for s in (chan, friend):
            s.close()
        stranger.close()


def test_counters_with_negative_or_non_numeric_values_are_malformed() -> None:
    for bad in ({"bad_packets": -5}, {"steps": 1.5}, {"x": [1]}):
        with pytest.raises(wire.WireError):
            wire.decode(wire.counters_msg(1, bad))  # type: ignore[arg-type]


def test_a_vehicle_hears_only_the_radio() -> None:
    radio = wire.Channel(TOKEN, ("127.0.0.1", 0), 1 << 16)
    vehicle = wire.Channel(TOKEN, ("127.0.0.1", 0), 1 << 16, peer=radio.sock.getsockname())
    other = wire.Channel(TOKEN, ("127.0.0.1", 0), 1 << 16)  # even with the token
    try:
        other.send(wire.finish_msg(), vehicle.sock.getsockname())
        radio.send(wire.step_msg(1, 0.5), vehicle.sock.getsockname())
        got = vehicle.receive()
        assert got is not None and got[0].kind == wire.STEP  # the kernel dropped the other
    finally:
        for c in (radio, vehicle, other):
            c.close()


def test_no_second_process_can_bind_a_link_port() -> None:
    with open_link("udpin:127.0.0.1:0") as link:
        port = link.local_address[1]  # type: ignore[attr-defined]
        thief = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        thief.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        with pytest.raises(OSError):
            thief.bind(("127.0.0.1", port))
        thief.close()


def test_a_link_with_a_peer_talks_to_it_only_and_udpout_binds_loopback() -> None:
    peer_port, own_port = free_udp_ports(2)
    with open_link(f"udpin:127.0.0.1:{own_port}", peer=("127.0.0.1", peer_port)) as link, \
            open_link(f"udpout:127.0.0.1:{own_port}", bind_port=peer_port) as peer:
        assert peer.local_address[0] == "127.0.0.1"  # type: ignore[attr-defined]
        stranger = _raw()
        stranger.sendto(b"from a stranger", ("127.0.0.1", own_port))
        peer.send(b"from the peer")
        assert link.recv(2.0) == b"from the peer"
        link.send(b"reply")
        assert peer.recv(2.0) == b"reply"
        with pytest.raises(LinkTimeout):
            link.recv(0.05)
        stranger.close()


def test_oversize_datagrams_are_dropped_unread_at_constant_cost() -> None:
    with open_link("udpin:127.0.0.1:0") as link:
        port = link.local_address[1]  # type: ignore[attr-defined]
        s = _raw()
        for _ in range(3):  # what the default receive buffer holds of them
            s.sendto(b"\xfd" * 60000, ("127.0.0.1", port))
        s.sendto(b"ok", ("127.0.0.1", port))
        start = time.perf_counter()
        assert link.recv(2.0) == b"ok"
        per_datagram_s = (time.perf_counter() - start) / 4
        s.close()
        assert link.oversize == 3
        assert per_datagram_s < 1e-3  # was 39 ms to parse one 60 kB datagram
        assert MAX_DATAGRAM_BYTES < 60000
