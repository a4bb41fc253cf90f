"""Fake swarm peers for ``swarm fly`` tests: vehicles sending heartbeats and states over
127.0.0.1 UDP, as the leader's vehicle relays them."""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from follower_firmware.link import AIR_LINK, MavCodec, Signing, mavlink
from follower_firmware.messages import state_message

START = np.array([200.0, -400.0, np.pi / 2, 0.0, 15.0, 0.0])
OFFSETS = [(0, 0), (-17, 10), (-34, 20), (17, 10), (34, 20), (0, -18)]


@dataclass
class Peer:
    """One fake vehicle: heartbeats and ODOMETRY, as the leader's vehicle relays them."""

    sysid: int
    key: bytes | None
    compid: int = 1
    mav_type: int = mavlink.MAV_TYPE_FIXED_WING
    link_id: int = AIR_LINK

    def __post_init__(self) -> None:
        signing = None if self.key is None else Signing(self.key, self.link_id)
        self.codec = MavCodec(self.sysid, self.compid, signing=signing)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.received = b""
        self.sent: list[bytes] = []
        """every datagram this peer sent, in order"""

    def tick(self, port: int, t_s: float) -> None:
        dx, dy = OFFSETS[self.sysid - 1]
        hb = mavlink.MAVLink_heartbeat_message(self.mav_type, mavlink.MAV_AUTOPILOT_GENERIC,
                                               0, 0, mavlink.MAV_STATE_ACTIVE, 3)
        state = state_message(START + [dx, dy + 7.5 * t_s, 0, 0, 0, 0], t_s, 100.0)
        data = self.codec.encode(hb) + self.codec.encode(state)
        self.sent.append(data)
        self.sock.sendto(data, ("127.0.0.1", port))
        self.drain()

    def drain(self) -> None:
        """Take in what arrived for this peer."""
        try:
            while True:
                self.received += self.sock.recv(4096)
        except BlockingIOError:
            pass


@contextmanager
def swarm(peers: list[Peer], port: int) -> Iterator[list[Peer]]:
    """Fake peers sending to ``port`` every 0.1 s until the block ends."""
    stop = threading.Event()

    def loop() -> None:
        t0 = time.monotonic()
        while not stop.is_set():
            now = time.monotonic() - t0
            for p in peers:
                p.tick(port, now)
            stop.wait(0.1)

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    try:
        yield peers
    finally:
        stop.set()
        th.join()
        for p in peers:
            p.sock.close()
