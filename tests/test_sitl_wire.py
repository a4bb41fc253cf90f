"""The simulator's side-channel datagrams: round trips, and malformed input is rejected."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from swarm_sitl.processes import wire


def test_round_trips() -> None:
    state = np.arange(6, dtype=float) * 1.5
    m = wire.decode(wire.reply_msg(7, 3, state, [b"ab", b"", b"xyz"]))
    assert (m.kind, m.tick, m.node, m.state) == (wire.REPLY, 7, 3, tuple(state))
    assert m.packets == ((3, b"ab"), (3, b""), (3, b"xyz"))
    m = wire.decode(wire.round_msg(9, 4.5, True, [(1, b"p"), (2, b"q")]))
    assert (m.tick, m.now_s, m.decide, m.packets) == (9, 4.5, True, ((1, b"p"), (2, b"q")))
    m = wire.decode(wire.air_msg(5, [b"one", b"two"]))
    assert m.node == 5 and m.packets == ((5, b"one"), (5, b"two"))
    assert wire.decode(wire.counters_msg(2, {"bad_packets": 4})).counters == {"bad_packets": 4}
    assert wire.decode(wire.start_msg(12.25)).now_s == 12.25
    m = wire.decode(wire.lost_msg(wire.LAUNCHER, wire.LEADER_PROCESS, "killed by SIGKILL"))
    assert (m.kind, m.node, m.subject, m.text) == (wire.LOST, wire.LAUNCHER,
                                                   wire.LEADER_PROCESS, "killed by SIGKILL")


@pytest.mark.parametrize("data", [
    b"", b"Z", wire.step_msg(1, 0.5)[:-1], wire.round_msg(1, 0.5, False, [(1, b"abc")])[:-1],
    wire.reply_msg(1, 1, np.zeros(6), [b"x"]) + b"trailing", wire.COUNTERS + b"\x01[1, 2]",
    wire.COUNTERS + b"\x01\xff\xfe", wire.AIR + b"\x01\x00\x00", wire.LOST + b"\x00",
    wire.LOST + b"\x00\x07why", wire.LOST + b"\x00\x01" + b"x" * (wire.MAX_REASON_BYTES + 1),
])
def test_malformed_datagrams_raise_wire_error(data: bytes) -> None:
    with pytest.raises(wire.WireError):
        wire.decode(data)


Counted = Callable[[], dict[str, int]]


def _channel(own: int, peer: int) -> tuple[object, Counted]:
    chan = wire.Channel(b"k" * wire.TOKEN_BYTES, ("127.0.0.1", own), 1 << 16,
                        peer=("127.0.0.1", peer))
    return chan, lambda: {"before_connect": chan.stats.before_connect,
                          "foreign": chan.stats.foreign, "dropped": chan.stats.total}


def _companion_link(own: int, peer: int) -> tuple[object, Counted]:
    from follower_firmware.link import open_link

    link = open_link(f"udpin:127.0.0.1:{own}", peer=("127.0.0.1", peer))
    return link, lambda: {"before_connect": link.before_connect, "foreign": 0,
                          "dropped": link.before_connect + link.oversize}


@pytest.mark.parametrize("make", [_channel, _companion_link], ids=["wire", "companion link"])
def test_a_datagram_before_the_connect_is_dropped_counted_and_none_after(monkeypatch, make
                                                                         ) -> None:
    """A vehicle's socket to the radio, and the leader's vehicle's MAVLink link to the leader
    process, are connected to their peer, so the kernel drops anyone else's datagrams; what
    reached the port in the moment between the bind and the connect is read and dropped at
    the connect, and counted apart (else an outsider's frames queued there would reach the
    firmware as the leader's)."""
    import select
    import socket

    from swarm_sitl.processes.launcher import free_udp_ports

    own, peer = free_udp_ports(2)
    outsider = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    real_connect = socket.socket.connect

    def connect_late(sock: socket.socket, addr: tuple[str, int]) -> None:
        outsider.sendto(b"\x00" * 40, sock.getsockname())  # in the window
        select.select([sock], [], [], 1.0)
        real_connect(sock, addr)

    monkeypatch.setattr(socket.socket, "connect", connect_late)
    sock, counted = make(own, peer)
    monkeypatch.undo()
    try:
        assert counted()["before_connect"] == 1 and counted()["foreign"] == 0
        outsider.sendto(b"\x00" * 40, ("127.0.0.1", own))
        assert not select.select([sock], [], [], 0.2)[0]  # connected: the kernel dropped it
        assert counted()["dropped"] == 1
    finally:
        sock.close()  # type: ignore[attr-defined]
        outsider.close()
