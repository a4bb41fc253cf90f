"""The ground-station router: one aggregate endpoint for the six vehicles, and one endpoint
of each vehicle's own, as multi-vehicle ArduPilot SITL and mavlink-router give them.

Every vehicle sends its ground-station frames to this process (UDP on HOST, from the port
the run gave it, :attr:`RunConfig.gcs_ports`; datagrams from any other address are dropped
and counted). The router hands the frames on, unchanged:

* **aggregate**: to ``--gcs`` (``udpout:HOST:PORT``, by default 127.0.0.1:14550), all six
  vehicles from one socket (what arrived together joined into datagrams of at most
  :data:`AGGREGATE_DATAGRAM_BYTES`: a station's socket buffer holds far fewer small
  datagrams than bytes, and a lockstep flight sends in bursts), so a plain ``udpin``
  station (pymavlink, dronekit, MAVProxy, QGroundControl) that answers whoever sent last
  still reaches every vehicle. What the
  station sends there is routed by each frame's ``target_system``, as mavlink-router and
  MAVProxy's outputs route: a frame for system N goes to vehicle N only, a frame with no
  target or target 0 to all six. A datagram is passed on whole to every vehicle one of its
  frames is for (the vehicles drop frames meant for another system themselves), so bytes that
  are not a frame (garbage, a torn frame) reach all six, to be counted there.
* **per vehicle, TCP**: vehicle sysid N listens on ``tcp_base + 10 * (N - 1)`` (5760, 5770,
  ...: ArduPilot SITL's SERIAL0 of instance N - 1); several clients may connect. What a
  client sends goes to that vehicle only, in whole frames (a stream has no datagrams).
* **per vehicle, UDP**: vehicle sysid N on ``udp_base + N`` (14561 ... 14566), a ``udpin``
  server as MAVProxy's: it streams to whoever sent to it last (a station on ``udpout:``
  sends a heartbeat first), and hands each datagram it receives to vehicle N, whole.

A client that stops reading on TCP is dropped once its backlog passes
:data:`TCP_BACKLOG_BYTES`, so it cannot hold up the others. On exit the router writes its
counters to ``gcs_router.json`` in the run directory.

In a companion run (:attr:`RunConfig.companions`), where no vehicle process logs, the router
also keeps each vehicle's ``vehicleN.tlog`` of what it sent, on the wall clock
(``swarm_sitl.processes.gcs_tlog``); in every other run the vehicle processes write them.
"""

from __future__ import annotations

import argparse
import json
import select
import signal
import socket
import struct
import sys
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

from follower_firmware.framing import MAGIC_V1, MAGIC_V2, frame_length, leading_frames
from follower_firmware.link import LinkError, mavlink, open_link
from follower_firmware.process import process_main
from follower_firmware.transport import UdpLink
from swarm_sitl.processes.gcs_tlog import VehicleTlogs
from swarm_sitl.processes.run_config import HOST, RunConfig

TCP_STRIDE = 10
"""ports between two vehicles' TCP endpoints, as ArduPilot's multi-instance SITL"""
TCP_BACKLOG_BYTES = 1 << 20
"""unsent bytes past which a TCP client that does not read is dropped"""
POLL_S = 1.0
AGGREGATE_DATAGRAM_BYTES = 1400
"""the longest datagram of joined frames sent to the aggregate (within a 1500-byte MTU)"""
BATCH_MAX = 64
"""vehicle datagrams joined at most per pass (then the endpoints' turn)"""
MAX_DATAGRAM = 65535


def tcp_port(base: int, sysid: int) -> int:
    """Vehicle ``sysid``'s TCP endpoint for a run whose first vehicle listens on ``base``."""
    return base + TCP_STRIDE * (sysid - 1)


def udp_port(base: int, sysid: int) -> int:
    """Vehicle ``sysid``'s UDP endpoint for a run with UDP base ``base``."""
    return base + sysid


def endpoint_ports(tcp_base: int, udp_base: int, count: int) -> list[int]:
    """Every per-vehicle port a run with these bases listens on (0: that kind is off)."""
    ports = [tcp_port(tcp_base, n) for n in range(1, count + 1)] if tcp_base else []
    return ports + ([udp_port(udp_base, n) for n in range(1, count + 1)] if udp_base else [])


class HasFileno(Protocol):
    """What select takes: a socket, a link, a TCP client."""

    def fileno(self) -> int:
        """The descriptor to wait on."""


def _target_offsets() -> dict[int, int]:
    """Message id -> byte offset of ``target_system`` in its payload (wire order), for every
    message of the dialect that has one."""
    out: dict[int, int] = {}
    for msgid, cls in mavlink.mavlink_map.items():
        if "target_system" not in cls.ordered_fieldnames:
            continue
        at = 0
        for k, name in enumerate(cls.ordered_fieldnames):
            if name == "target_system":
                out[msgid] = at
                break
            size = struct.calcsize("<" + chr(cls.native_format[k + 1]))
            at += size * max(1, cls.array_lengths[k])
    return out


_TARGET_AT = _target_offsets()
"""read from the frame's bytes, not a decode: the router looks at every frame a station
sends, and a flood must cost it little (the vehicle checks CRC and signature itself)"""


def targets_of(data: bytes, count: int) -> set[int]:
    """Node indices a station's datagram is for: the vehicles its frames name, all of them
    for a frame with no target (or target 0) and for bytes that are not a frame."""
    out: set[int] = set()
    every = set(range(count))
    end = 0
    for i, total in leading_frames(data):
        end = i + total
        if data[i] == MAGIC_V2:
            msgid, payload, size = int.from_bytes(data[i + 7:i + 10], "little"), i + 10, \
                data[i + 1]
        else:
            msgid, payload, size = data[i + 5], i + 6, data[i + 1]
        at = _TARGET_AT.get(msgid)
        # MAVLink 2 cuts a payload's trailing zeros: a target past the end is 0
        target = data[payload + at] if at is not None and at < size else 0
        if target == 0:
            return every
        if 1 <= target <= count:
            out.add(target - 1)
    if end < len(data):
        return every  # garbage or a torn frame: every vehicle counts it
    return out


def split_frames(buf: bytearray) -> list[bytes]:
    """Take the whole frames (and any garbage before them) off the front of a stream
    buffer; what is left is the start of a frame still arriving."""
    out: list[bytes] = []
    i, n = 0, len(buf)
    while i < n:
        if buf[i] not in (MAGIC_V1, MAGIC_V2):
            j = i
            while j < n and buf[j] not in (MAGIC_V1, MAGIC_V2):
                j += 1
            out.append(bytes(buf[i:j]))  # the vehicle counts it as garbage
            i = j
            continue
        total = frame_length(buf, i)
        if total is None or i + total > n:
            break
        out.append(bytes(buf[i:i + total]))
        i += total
    del buf[:i]
    return out


@dataclass
class RouterCounters:
    """What the router passed on and dropped."""

    from_vehicles: int = 0
    """datagrams from the vehicles"""
    to_aggregate: int = 0
    """datagrams sent to the aggregate station (each holds one or more vehicle datagrams)"""
    aggregate_refused: int = 0
    """datagrams the aggregate station's port refused (no station listening)"""
    from_aggregate: int = 0
    unroutable: int = 0
    """station datagrams for a system that is not in the run"""
    from_endpoints: int = 0
    """datagrams and frames from the per-vehicle endpoints"""
    foreign: int = 0
    """datagrams on the vehicles' port from an address that is no vehicle's"""
    tcp_clients: int = 0
    tcp_dropped: int = 0
    """TCP clients dropped for not reading"""
    aggregate_oversize: int = 0
    """station datagrams too big to be MAVLink, dropped unread (the aggregate link counts them)"""


class TcpClient:
    """One station on a vehicle's TCP endpoint: its input buffer and unsent output."""

    def __init__(self, sock: socket.socket, node: int) -> None:
        self.sock = sock
        self.node = node
        self.inbuf = bytearray()
        self.outbuf = bytearray()
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def fileno(self) -> int:
        """The socket's descriptor, for select."""
        return self.sock.fileno()

    def queue(self, data: bytes) -> bool:
        """Send ``data`` now or later; False once the backlog is too long (drop me)."""
        self.outbuf += data
        return self.flush() and len(self.outbuf) <= TCP_BACKLOG_BYTES

    def flush(self) -> bool:
        """Send what the kernel takes; False if the connection is gone."""
        try:
            while self.outbuf:
                sent = self.sock.send(self.outbuf)
                del self.outbuf[:sent]
        except BlockingIOError:
            return True
        except OSError:
            return False
        return True


class Router:
    """The process: the vehicles' socket, the aggregate link and the per-vehicle endpoints."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.count = len(cfg.gcs_ports)
        self.node_of = {(HOST, port): node for node, port in enumerate(cfg.gcs_ports)}
        self.counters = RouterCounters()
        self.tlogs = VehicleTlogs(cfg.log_dir, self.count) if cfg.companions else None
        """companion runs only: the vehicles' tlogs (elsewhere the vehicle processes')"""
        self.inner = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.inner.bind((HOST, cfg.router_port))
        link = open_link(cfg.gcs_url)
        if not isinstance(link, UdpLink):
            link.close()
            raise LinkError(f"the aggregate ground station {cfg.gcs_url!r} must be "
                            "udpout:HOST:PORT")
        self.aggregate = link
        self.listeners: dict[socket.socket, int] = {}
        self.clients: list[TcpClient] = []
        self.udp: dict[socket.socket, int] = {}
        self.udp_peer: dict[int, tuple[str, int]] = {}
        for node in range(self.count):
            if cfg.gcs_tcp_base:
                lst = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                lst.bind((HOST, tcp_port(cfg.gcs_tcp_base, node + 1)))
                lst.listen(4)
                self.listeners[lst] = node
            if cfg.gcs_udp_base:
                us = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                us.bind((HOST, udp_port(cfg.gcs_udp_base, node + 1)))
                self.udp[us] = node

    @property
    def label(self) -> str:
        """Who speaks in this process's error lines."""
        return "gcs router"

    def run(self) -> None:
        """Pass datagrams on until the launcher stops the process (SIGTERM)."""
        while True:
            sources: list[HasFileno] = [self.inner, self.aggregate, *self.listeners,
                                        *self.clients, *self.udp]
            writers = [c for c in self.clients if c.outbuf]
            ready, writable, _ = select.select(sources, writers, [], POLL_S)
            for client in writable:
                if not client.flush():
                    self._drop(client)
            for src in ready:
                self._serve(src)
            if self.tlogs is not None:
                self.tlogs.tick()

    def _serve(self, src: HasFileno) -> None:
        if src is self.inner:
            self._from_vehicle()
        elif src is self.aggregate:
            self._from_aggregate()
        elif isinstance(src, socket.socket) and src in self.listeners:
            conn, _ = src.accept()
            self.clients.append(TcpClient(conn, self.listeners[src]))
            self.counters.tcp_clients += 1
        elif isinstance(src, TcpClient):
            self._from_tcp(src)
        elif isinstance(src, socket.socket):
            data, addr = src.recvfrom(MAX_DATAGRAM)
            node = self.udp[src]
            self.udp_peer[node] = (str(addr[0]), int(addr[1]))
            self.counters.from_endpoints += 1
            self._to_vehicle(node, data)

    def _from_vehicle(self) -> None:
        """Everything the vehicles have sent by now: to the aggregate in few datagrams (a
        station's socket buffer holds far fewer small datagrams than bytes), and to each
        vehicle's own endpoint as it came."""
        batch = bytearray()
        for _ in range(BATCH_MAX):
            try:
                data, addr = self.inner.recvfrom(MAX_DATAGRAM, socket.MSG_DONTWAIT)
            except BlockingIOError:
                break
            node = self.node_of.get((str(addr[0]), int(addr[1])))
            if node is None:
                self.counters.foreign += 1
                continue
            self.counters.from_vehicles += 1
            if self.tlogs is not None:
                self.tlogs.record(node, data)
            if len(batch) + len(data) > AGGREGATE_DATAGRAM_BYTES:
                self._to_aggregate(bytes(batch))
                batch.clear()
            batch += data
            self._to_endpoints(node, data)
        if batch:
            self._to_aggregate(bytes(batch))

    def _to_aggregate(self, data: bytes) -> None:
        try:
            self.aggregate.send(data)
            self.counters.to_aggregate += 1
        except ConnectionRefusedError:
            self.counters.aggregate_refused += 1  # no station on the aggregate: fly on

    def _to_endpoints(self, node: int, data: bytes) -> None:
        for client in [c for c in self.clients if c.node == node]:
            if not client.queue(data):
                self.counters.tcp_dropped += 1
                self._drop(client)
        peer = self.udp_peer.get(node)
        if peer is not None:
            sock = next(s for s, n in self.udp.items() if n == node)
            try:
                sock.sendto(data, peer)
            except ConnectionRefusedError:
                self.udp_peer.pop(node, None)  # the station went away

    def _from_aggregate(self) -> None:
        try:
            data = self.aggregate.recv(0.0)
        except (TimeoutError, ConnectionRefusedError):
            self.counters.aggregate_refused += 1  # an ICMP refusal surfaced on receive
            return
        self.counters.from_aggregate += 1
        nodes = targets_of(data, self.count)
        if not nodes:
            self.counters.unroutable += 1
        for node in sorted(nodes):
            self._to_vehicle(node, data)

    def _from_tcp(self, client: TcpClient) -> None:
        try:
            chunk = client.sock.recv(MAX_DATAGRAM)
        except BlockingIOError:
            return
        except OSError:
            chunk = b""
        if not chunk:
            self._drop(client)
            return
        client.inbuf += chunk
        for frame in split_frames(client.inbuf):
            self.counters.from_endpoints += 1
            self._to_vehicle(client.node, frame)

    def _to_vehicle(self, node: int, data: bytes) -> None:
        try:
            self.inner.sendto(data, (HOST, self.cfg.gcs_ports[node]))
        except ConnectionRefusedError:
            pass  # the vehicle has gone (the run is ending); the station's frame is lost

    def _drop(self, client: TcpClient) -> None:
        if client in self.clients:
            self.clients.remove(client)
        client.sock.close()

    def close(self) -> None:
        """Close the tlogs, write the counters and close every socket."""
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if self.tlogs is not None:
            self.tlogs.close()
        self.counters.aggregate_oversize = self.aggregate.oversize
        path = Path(self.cfg.log_dir) / "gcs_router.json"
        path.write_text(json.dumps(asdict(self.counters), indent=2) + "\n")
        for sock in [self.inner, *self.listeners, *self.udp, *(c.sock for c in self.clients)]:
            sock.close()
        self.aggregate.close()


def main(argv: Iterable[str] | None = None) -> int:
    """Entry point: ``python -m swarm_sitl.processes.gcs_router --config run.json``."""

    def build(args: argparse.Namespace) -> Router:
        return Router(RunConfig.read(args.config))

    return process_main("the SITL's ground-station router", argv, build, errors=(OSError,),
                        stopped_code=0)


if __name__ == "__main__":
    sys.exit(main())
