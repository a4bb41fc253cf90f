"""The simulator's side-channel datagrams: round trips, and malformed input is rejected."""

from __future__ import annotations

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
