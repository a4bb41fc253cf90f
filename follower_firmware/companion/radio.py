"""The radio between companions: UDP on a mesh network, or a serial telemetry radio.

What travels is the firmware's air packets (:func:`follower_firmware.messages.pack_air`: a
6-byte envelope with the sender's node index, the next hop and the hop count, then one
signed MAVLink 2 frame), exactly as in the SITL's radio.

* ``udp:HOST:PORT`` -- a mesh network (an IP mesh radio, Wi-Fi ad hoc, a wire). The link
  binds ``HOST:PORT`` and sends every packet as one datagram to each listed peer
  (``peers``, unicast; the mesh then carries it as far as its radio reaches), or to one
  ``broadcast`` address where the mesh allows broadcast (``SO_BROADCAST``). With peers
  listed, datagrams from any other address are dropped unread (counted in ``strangers``);
  on broadcast everyone is heard, and the frames' signatures decide.
* ``serial:DEVICE:BAUD`` -- a transparent serial telemetry radio (e.g. SiK firmware, air
  rate as fast as the range allows, ``MAVLINK = 0`` so it frames nothing itself). Packets
  are written back to back; the reader finds each by its envelope (``SA``, version 1)
  followed by a MAVLink frame's length, and skips bytes that start none.

Range, loss and who hears whom are the radio's business, as they are the SITL radio's.
"""

from __future__ import annotations

import socket

from follower_firmware.framing import FrameStream
from follower_firmware.link import LinkError, open_link
from follower_firmware.messages import AIR_MAGIC, AIR_VERSION
from follower_firmware.transport import MAX_DATAGRAM_BYTES, Link, LinkTimeout

_ENVELOPE = 6
_HEAD = AIR_MAGIC + bytes([AIR_VERSION])


def parse_host_port(text: str, what: str) -> tuple[str, int]:
    """``HOST:PORT`` as a pair; LinkError naming ``what`` and the text otherwise."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) <= 65535:
        raise LinkError(f"{what} {text!r}: expected HOST:PORT, e.g. 127.0.0.1:14600")
    return host, int(port)


class Radio:
    """A radio link: whole air packets out and in."""

    url: str
    strangers = 0
    """datagrams from addresses that are not listed peers (dropped unread)"""

    def send(self, packet: bytes) -> None:
        """Transmit one air packet."""
        raise NotImplementedError

    def recv(self, timeout_s: float) -> list[bytes]:
        """The air packets that arrived (possibly none: a stranger, a partial frame);
        LinkTimeout if nothing arrived within ``timeout_s``."""
        raise NotImplementedError

    def fileno(self) -> int:
        """The descriptor to select on."""
        raise NotImplementedError

    def close(self) -> None:
        """Release the link."""
        raise NotImplementedError


class MeshRadio(Radio):
    """UDP on a mesh: unicast to listed peers, or one broadcast address (module doc)."""

    def __init__(self, url: str, bind: tuple[str, int], peers: tuple[tuple[str, int], ...],
                 broadcast: tuple[str, int] | None) -> None:
        if bool(peers) == (broadcast is not None):
            raise LinkError(f"{url}: give the radio's peers or one broadcast address "
                            "(exactly one of the two)")
        self.url = url
        self.strangers = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind(bind)
            if broadcast is not None:
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
                self._to = [(socket.gethostbyname(broadcast[0]), broadcast[1])]
            else:
                self._to = [(socket.gethostbyname(h), p) for h, p in peers]
        except OSError:
            self._sock.close()
            raise
        self._listed = None if broadcast is not None else set(self._to)
        self._buf = bytearray(MAX_DATAGRAM_BYTES)

    @property
    def local_address(self) -> tuple[str, int]:
        """(host, port) the radio's socket is bound to."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    def send(self, packet: bytes) -> None:
        """One datagram to each peer (or the broadcast address); a refused peer is skipped:
        an aircraft that is down must not stop the others hearing us."""
        for to in self._to:
            try:
                self._sock.sendto(packet, to)
            except ConnectionRefusedError:
                continue

    def recv(self, timeout_s: float) -> list[bytes]:
        """One datagram's packet (module doc)."""
        import select
        if not select.select([self._sock], [], [], timeout_s)[0]:
            raise LinkTimeout(f"nothing received within {timeout_s} s")
        try:
            size, addr = self._sock.recvfrom_into(self._buf, len(self._buf), socket.MSG_TRUNC)
        except ConnectionRefusedError:
            return []  # an earlier datagram to a peer that is not up: nothing arrived
        if size > len(self._buf):
            return []
        if self._listed is not None and (str(addr[0]), int(addr[1])) not in self._listed:
            self.strangers += 1
            return []
        return [bytes(self._buf[:size])]

    def fileno(self) -> int:
        """The socket's descriptor."""
        return self._sock.fileno()

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()


class PacketStream(FrameStream):
    """Air packets out of a byte stream (a serial radio): see the module doc."""

    def __init__(self) -> None:
        super().__init__(head=_HEAD, envelope=_ENVELOPE)


class SerialRadio(Radio):
    """A transparent serial telemetry radio (module doc)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.strangers = 0
        self._link: Link = open_link(url)
        self._stream = PacketStream()

    def send(self, packet: bytes) -> None:
        """Write the packet to the radio."""
        self._link.send(packet)

    def recv(self, timeout_s: float) -> list[bytes]:
        """The packets completed by what the radio delivered."""
        return self._stream.feed(self._link.recv(timeout_s))

    def fileno(self) -> int:
        """The tty's descriptor."""
        fd: int = self._link.fileno()  # type: ignore[attr-defined]
        return fd

    def close(self) -> None:
        """Close the tty."""
        self._link.close()


def open_radio(url: str, peers: tuple[str, ...] = (), broadcast: str | None = None) -> Radio:
    """The radio ``url`` names: ``udp:HOST:PORT`` (with ``peers`` or ``broadcast``, each
    ``HOST:PORT``) or ``serial:DEVICE:BAUD``; LinkError (one line) on a bad one."""
    scheme, _, rest = url.partition(":")
    if scheme == "udp":
        return MeshRadio(url, parse_host_port(rest, "radio link udp:"),
                         tuple(parse_host_port(p, "radio peer") for p in peers),
                         None if broadcast is None else parse_host_port(broadcast,
                                                                        "radio broadcast"))
    if scheme == "serial":
        if peers or broadcast is not None:
            raise LinkError(f"radio {url}: peers and broadcast are for a udp: radio")
        return SerialRadio(url)
    raise LinkError(f"bad radio link {url!r}: use udp:HOST:PORT (a mesh network) or "
                    "serial:DEVICE:BAUD (a telemetry radio)")
