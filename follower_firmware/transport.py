"""Byte-datagram transports: the :class:`Link` interface and the UDP, serial and TCP links.

A link moves bytes and knows nothing of MAVLink (:mod:`follower_firmware.link` chooses one
by URL and holds the codec). No socket sets SO_REUSEADDR, so no second process can bind a
port a peer depends on. A udpout link binds the loopback when its peer is on the loopback,
any address otherwise. Socket errors propagate unchanged; nothing arriving in time is a
typed :class:`LinkTimeout`.
"""

from __future__ import annotations

import os
import select
import socket
import termios
import time
import tty
from abc import ABC, abstractmethod
from types import TracebackType

MAX_FRAME_BYTES = 280
"""the longest MAVLink 2 frame: 10 header + 255 payload + 2 CRC + 13 signature"""
MAX_DATAGRAM_BYTES = 8 * MAX_FRAME_BYTES
"""the longest datagram a link takes (the leader sends six setpoints in one)"""


class LinkError(OSError):
    """A link cannot do what was asked (bad URL, read-only link, no peer yet, corrupt log)."""


class LinkTimeout(TimeoutError):
    """Nothing arrived within the requested timeout."""



def discard_queued(sock: socket.socket) -> int:
    """Read and drop every datagram waiting on ``sock`` now; how many there were.

    A UDP socket connected to its peer after its bind still holds what anyone sent it in
    between (the kernel filters by peer only from the connect on), so a socket that is to
    hear its peer alone drops those first.
    """
    count = 0
    while True:
        try:
            sock.recv(1, socket.MSG_DONTWAIT)  # a datagram read is consumed whole
        except BlockingIOError:
            return count
        except ConnectionRefusedError:
            continue  # an ICMP error queued for the socket: nothing to read
        count += 1


class Link(ABC):
    """A bidirectional byte-datagram transport. Socket errors propagate unchanged."""

    url: str
    oversize: int = 0
    """datagrams dropped unread for being longer than MAX_DATAGRAM_BYTES"""
    before_connect: int = 0
    """datagrams from anyone that reached a fixed-peer link between its bind and its
    connect, dropped unread"""

    @abstractmethod
    def send(self, data: bytes) -> None:
        """Transmit ``data`` as one datagram (or write it to the stream)."""

    @abstractmethod
    def recv(self, timeout_s: float) -> bytes:
        """The next datagram; raises :class:`LinkTimeout` if none arrives in ``timeout_s``."""

    @abstractmethod
    def close(self) -> None:
        """Release the transport; safe to call twice."""

    def __enter__(self) -> Link:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


def _wait_readable(fd: int | socket.socket, timeout_s: float) -> None:
    if timeout_s < 0:
        raise ValueError(f"timeout_s must be >= 0, got {timeout_s}")
    ready, _, _ = select.select([fd], [], [], timeout_s)
    if not ready:
        raise LinkTimeout(f"nothing received within {timeout_s} s")


class UdpLink(Link):
    """UDP either bound to a listening address (udpin) or aimed at a remote one (udpout).

    A link with a fixed peer (udpout, or udpin given ``peer``) is a connected socket: the
    kernel delivers it nothing from anyone else, and a reply never goes to a stranger.

    A plain udpin link replies to the last sender heard, unless it was opened with
    ``vouched=True``: then it only remembers who sent last (:attr:`last_sender`), and sends
    nowhere until its owner, having checked that sender's frames (their signature), calls
    :meth:`adopt`. One datagram from a stranger then cannot redirect the replies.
    """

    def __init__(self, url: str, host: str, port: int, listen: bool,
                 peer: tuple[str, int] | None = None, bind_port: int = 0,
                 vouched: bool = False) -> None:
        self.url = url
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._peer: tuple[str, int] | None = None
        try:
            if listen:
                self._sock.bind((host, port))
                if peer is not None:
                    self._peer = (socket.gethostbyname(peer[0]), peer[1])
            else:
                self._peer = (socket.gethostbyname(host), port)
                local = "127.0.0.1" if self._peer[0].startswith("127.") else "0.0.0.0"
                self._sock.bind((local, bind_port))
            if self._peer is not None:
                self._sock.connect(self._peer)
                self.before_connect = discard_queued(self._sock)
        except OSError:
            self._sock.close()
            raise
        self._listen = listen and peer is None
        self._vouched = vouched
        self.last_sender: tuple[str, int] | None = None
        """who sent the latest datagram (a plain udpin link)"""
        self._buf = bytearray(MAX_DATAGRAM_BYTES)

    @property
    def local_address(self) -> tuple[str, int]:
        """(host, port) this link's socket is bound to."""
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    @property
    def peer(self) -> tuple[str, int] | None:
        """Where :meth:`send` goes: the fixed peer, or a plain udpin's last (or last vouched
        for) sender."""
        return self._peer

    def fileno(self) -> int:
        """The socket's descriptor, for selectors."""
        return self._sock.fileno()

    def send(self, data: bytes) -> None:
        """Send one datagram to :attr:`peer`."""
        if self._peer is None:
            raise LinkError(f"{self.url}: nothing received yet, so there is no peer to reply to")
        self._sock.sendto(data, self._peer)

    def recv(self, timeout_s: float) -> bytes:
        """Next datagram; a plain udpin link remembers its sender as the reply peer.

        A datagram longer than MAX_DATAGRAM_BYTES is dropped unread (counted in
        :attr:`oversize`): the kernel copies at most the buffer and reports the true length.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            _wait_readable(self._sock, max(0.0, deadline - time.monotonic()))
            size, addr = self._sock.recvfrom_into(self._buf, len(self._buf), socket.MSG_TRUNC)
            if size <= len(self._buf):
                break
            self.oversize += 1
        if self._listen:
            self.last_sender = (str(addr[0]), int(addr[1]))
            if not self._vouched:
                self._peer = self.last_sender
        return bytes(self._buf[:size])

    def adopt(self) -> bool:
        """Make :attr:`last_sender` the peer replies go to (a vouched udpin link, once its
        owner checked that sender's datagram); whether the peer changed."""
        if not (self._listen and self._vouched) or self.last_sender in (None, self._peer):
            return False
        self._peer = self.last_sender
        return True

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()



_BAUDS = {b: getattr(termios, f"B{b}") for b in (9600, 19200, 38400, 57600, 115200, 230400,
                                                   460800, 921600) if hasattr(termios, f"B{b}")}


class SerialLink(Link):
    """A raw tty (8N1, no flow control) through termios; recv returns what is available."""

    def __init__(self, url: str, device: str, baud: int) -> None:
        if baud not in _BAUDS:
            raise LinkError(f"{url}: unsupported baud {baud}; use one of {sorted(_BAUDS)}")
        self.url = url
        self._fd = os.open(device, os.O_RDWR | os.O_NOCTTY)
        try:
            if not os.isatty(self._fd):
                raise LinkError(f"{url}: {device} is not a terminal (a serial port or pty)")
            tty.setraw(self._fd)
            attrs = termios.tcgetattr(self._fd)
            attrs[4] = attrs[5] = _BAUDS[baud]
            termios.tcsetattr(self._fd, termios.TCSANOW, attrs)
        except termios.error as exc:
            os.close(self._fd)
            raise LinkError(f"{url}: {device} refused the serial settings ({exc})") from exc
        except LinkError:
            os.close(self._fd)
            raise
        self._closed = False

    def fileno(self) -> int:
        """The tty's descriptor, for selectors."""
        return self._fd

    def send(self, data: bytes) -> None:
        """Write all of ``data``."""
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view):]

    def recv(self, timeout_s: float) -> bytes:
        """Whatever bytes are available (a stream: frames may span calls)."""
        _wait_readable(self._fd, timeout_s)
        return os.read(self._fd, 4096)

    def close(self) -> None:
        """Close the tty."""
        if not self._closed:
            self._closed = True
            os.close(self._fd)


class TcpLink(Link):
    """A TCP client: a byte stream, so frames may span :meth:`recv` calls."""

    def __init__(self, url: str, host: str, port: int, connect_timeout_s: float = 5.0) -> None:
        self.url = url
        self._sock = socket.create_connection((host, port), timeout=connect_timeout_s)
        self._sock.settimeout(None)

    def fileno(self) -> int:
        """The socket's descriptor, for selectors."""
        return self._sock.fileno()

    def send(self, data: bytes) -> None:
        """Write all of ``data``."""
        self._sock.sendall(data)

    def recv(self, timeout_s: float) -> bytes:
        """Whatever bytes are available; LinkError once the peer has closed the stream."""
        _wait_readable(self._sock, timeout_s)
        data = self._sock.recv(4096)
        if not data:
            raise LinkError(f"{self.url}: the peer closed the connection")
        return data

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()

