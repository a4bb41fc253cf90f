"""The MAVLink codec, the URL-chosen transports and tlog files."""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

import pytest
from pymavlink import mavutil

from follower_firmware.link import (
    MAX_DATAGRAM_BYTES,
    LinkError,
    LinkTimeout,
    MavCodec,
    TlogLink,
    TlogWriter,
    mavlink,
    open_link,
)


def _heartbeat(codec: MavCodec) -> bytes:
    return codec.encode(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC, 0, 7, 0, 3))


def test_codec_round_trip_and_sequence_numbers() -> None:
    tx, rx = MavCodec(3, 1), MavCodec(0, 0)
    frames = [_heartbeat(tx) for _ in range(3)]
    msgs = rx.parse(b"".join(frames))
    assert [m.get_seq() for m in msgs] == [0, 1, 2]
    assert all(m.get_srcSystem() == 3 and m.custom_mode == 7 for m in msgs)
    assert [bytes(m.get_msgbuf()) for m in msgs] == frames
    assert frames[0][0] == 0xFD  # MAVLink 2
    assert rx.stats.frames_ok == 3 and rx.stats.bad_packets == 0


def test_parser_drops_and_counts_bad_input_and_keeps_good_frames() -> None:
    tx, rx = MavCodec(2, 1), MavCodec(0, 0)
    good = _heartbeat(tx)
    bad_crc = bytearray(_heartbeat(tx))
    bad_crc[-1] ^= 0xFF
    v1 = mavlink.MAVLink_heartbeat_message(1, 0, 0, 0, 0, 3).pack(
        mavlink.MAVLink(None, 5, 1), force_mavlink1=True)
    data = (b"\x01\x02garbage" + good + bytes(bad_crc) + good + v1 + good
            + _heartbeat(tx)[:9])
    msgs = rx.parse(data)
    assert len(msgs) == 3 and all(bytes(m.get_msgbuf()) == good for m in msgs)
    st = rx.stats
    # each run of bad bytes counts once, by the kind of its first failure
    assert (st.garbage_runs, st.bad_crc, st.mavlink1, st.truncated) == (1, 1, 1, 1)
    assert st.bad_packets == 4


def test_a_datagram_counts_at_most_once_per_run_of_bad_bytes() -> None:
    rx = MavCodec(0, 0)
    rx.parse(bytes(range(256)) * 8)  # 2048 bytes, magic bytes among them: one bad run
    assert rx.stats.bad_packets == 1
    rx.parse(b"\xfd" * (MAX_DATAGRAM_BYTES + 1))
    assert rx.stats.oversize == 1 and rx.stats.bad_packets == 2


def test_parser_never_raises_on_random_bytes() -> None:
    rng = random.Random(4)
    rx = MavCodec(0, 0)
    good = _heartbeat(MavCodec(2, 1))
    for _ in range(2000):
        blob = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 80)))
        if rng.random() < 0.3:  # plant magic bytes and plausible headers
            blob = b"\xfd" + blob
        rx.parse(blob)
    assert rx.stats.bad_packets > 0
    assert len(rx.parse(good)) == 1


def test_udp_in_out_over_loopback_with_typed_timeout() -> None:
    with open_link("udpin:127.0.0.1:0") as server:
        port = server.local_address[1]
        with open_link(f"udpout:127.0.0.1:{port}") as client:
            with pytest.raises(LinkTimeout):
                server.recv(0.05)
            with pytest.raises(TimeoutError):  # LinkTimeout is a TimeoutError
                client.recv(0.0)
            client.send(b"ping")
            assert server.recv(1.0) == b"ping"
            server.send(b"pong")  # udpin replies to the last peer heard
            assert client.recv(1.0) == b"pong"


def test_udpin_without_peer_and_bad_urls_raise_clear_errors() -> None:
    with open_link("udpin:127.0.0.1:0") as server:
        with pytest.raises(LinkError, match="no peer"):
            server.send(b"x")
    for url in ("tcp:127.0.0.1", "udpin:127.0.0.1", "udpout:host:port", "serial:/dev/x",
                "ftp:127.0.0.1:21"):
        with pytest.raises(LinkError, match="bad link URL"):
            open_link(url)


def test_serial_link_over_a_pty() -> None:
    master, slave = os.openpty()
    try:
        with open_link(f"serial:{os.ttyname(slave)}:57600") as link:
            with pytest.raises(LinkTimeout):
                link.recv(0.01)
            os.write(master, b"\xfd\x01")
            assert link.recv(1.0) == b"\xfd\x01"
            link.send(b"abc")
            assert os.read(master, 16) == b"abc"
        with pytest.raises(LinkError, match="baud"):
            open_link(f"serial:{os.ttyname(slave)}:12345")
    finally:
        os.close(master)
        os.close(slave)


def test_tlog_written_is_readable_by_pymavlink_and_replays(tmp_path: Path) -> None:
    path = tmp_path / "run.tlog"
    tx = MavCodec(4, 1)
    frames = [_heartbeat(tx) for _ in range(5)]
    with TlogWriter(path) as log:
        for k, frame in enumerate(frames):
            log.write(frame, 10.0 + 0.5 * k)
    conn = mavutil.mavlink_connection(str(path))
    seen = []
    while (msg := conn.recv_match(type="HEARTBEAT")) is not None:
        seen.append((msg.get_srcSystem(), round(msg._timestamp, 6)))
    assert seen == [(4, 10.0 + 0.5 * k) for k in range(5)]
    with open_link(str(path)) as replay:
        assert isinstance(replay, TlogLink)
        assert [replay.recv(0.0) for _ in range(5)] == frames
        assert replay.last_time_s == 12.0
        with pytest.raises(EOFError):
            replay.recv(0.0)
        with pytest.raises(LinkError, match="read-only"):
            replay.send(b"x")
    dump = subprocess.run([sys.executable, str(Path(sys.executable).parent / "mavlogdump.py"),
                           "--types", "HEARTBEAT", str(path)],
                          capture_output=True, text=True, timeout=60, check=True)
    assert dump.stdout.count("HEARTBEAT") == 5


def test_firmware_imports_stay_in_their_layer() -> None:
    code = ("import sys, follower_firmware.node, follower_firmware.link; "
            "bad = [m for m in ('torch', 'gymnasium', 'swarm_sitl', 'leader_brain') "
            "if m in sys.modules]; print(','.join(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, check=True)
    assert out.stdout.strip() == ""
