"""``swarm fly --link udpin:``: nobody but the leader's vehicle can become the link's peer.

A listening link replies only to a sender whose frame passed the signature check as the
leader's vehicle's (system 1, component 1), or to the one ``--peer`` names. The stranger
here is another socket on the machine that knows the port and sends after every round of
the real peers, so that on a link that adopts any sender it would be the peer almost always.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from fake_peers import Peer, swarm

from follower_firmware.keys import link_key_path, load_or_create_set, new_key, read_key
from follower_firmware.link import MavCodec, mavlink
from swarm_sitl.processes.launcher import free_udp_ports


class Stranger(Peer):
    """Sends what it is given after each round of the real peers, and records any answer."""

    def __init__(self, frames: list[bytes] | None = None, source: Peer | None = None) -> None:
        super().__init__(99, None)
        self.frames = frames or []
        self.source = source
        """a real peer whose every datagram the stranger replays, just after it"""

    def tick(self, port: int, t_s: float) -> None:
        out = list(self.frames)
        if self.source is not None and self.source.sent:
            out.append(self.source.sent[-1])
        for data in out:
            self.sock.sendto(data, ("127.0.0.1", port))
        self.drain()


@pytest.fixture()
def setup(tmp_path: Path) -> tuple[Path, bytes, Path, int]:
    key_file = tmp_path / "swarm.key"
    key = new_key(key_file)
    plan = tmp_path / "plan.json"
    subprocess.run([sys.executable, "-m", "leader_brain.cli", "fly", "--write-plan", str(plan)],
                   check=True, capture_output=True, timeout=120)
    return key_file, key, plan, free_udp_ports(1)[0]


def _fly(key_file: Path, plan: Path, port: int, *extra: str) -> subprocess.CompletedProcess[str]:
    argv = [sys.executable, "-m", "leader_brain.cli", "fly", "--plan", str(plan), "--link",
            f"udpin:127.0.0.1:{port}", "--key-file", str(key_file), "--silent-s", "2",
            "--heard-s", "3", "--listen-s", "1", "--controller", "slot", "--dry-run",
            "--decisions", "3", *extra]
    return subprocess.run(argv, capture_output=True, text=True, timeout=90)


def _types(data: bytes) -> set[str]:
    return {m.get_type() for m in MavCodec(255, 0).parse(data)}


@pytest.mark.parametrize("attack", ["garbage", "replay"])
def test_a_stranger_never_becomes_the_peer(setup: tuple[Path, bytes, Path, int],
                                           attack: str) -> None:
    key_file, key, plan, port = setup
    peers = [Peer(i, key) for i in range(1, 7)]
    unsigned = MavCodec(77, 1)  # (an unsigned swarm sysid would stop the start-up check)
    hb = unsigned.encode(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 4, 3))
    stranger = (Stranger([b"\x00junk", hb]) if attack == "garbage"
                else Stranger(source=peers[0]))
    with swarm([*peers, stranger], port):
        res = _fly(key_file, plan, port)
    assert res.returncode == 0, res.stdout + res.stderr
    assert stranger.received == b"", _types(stranger.received)
    assert "HEARTBEAT" in _types(peers[0].received)


def test_an_unsigned_udpin_leader_needs_a_peer(setup: tuple[Path, bytes, Path, int]) -> None:
    key_file, _, plan, port = setup
    res = _fly(key_file, plan, port, "--unsigned")
    assert res.returncode == 2
    assert res.stderr.strip().splitlines() == [
        f"swarm fly: error: --link udpin:127.0.0.1:{port} --unsigned: give --peer HOST:PORT "
        "(without signing, the link cannot tell its vehicle from a stranger)"]


def test_peer_fixes_the_only_peer(setup: tuple[Path, bytes, Path, int]) -> None:
    key_file, key, plan, port = setup
    peers = [Peer(i, key) for i in range(1, 7)]
    vehicle = peers[0]  # the kernel delivers only its datagrams, and only it hears the leader
    addr = vehicle.sock.getsockname()
    with swarm(peers, port):
        res = _fly(key_file, plan, port, "--peer", f"{addr[0]}:{addr[1]}", "--expect", "1")
    assert res.returncode == 0, res.stdout + res.stderr
    assert "HEARTBEAT" in _types(vehicle.received)
    assert all(p.received == b"" for p in peers if p is not vehicle)


def test_a_follower_key_posing_as_the_leaders_vehicle_is_not_adopted(tmp_path: Path) -> None:
    """Keys per link: UAV 3's captured key signs frames as system 1 (the leader's vehicle).
    The leader checks frames from system 1 with UAV 1's key only."""
    key_file = tmp_path / "swarm.key"
    load_or_create_set(key_file)
    plan = tmp_path / "plan.json"
    subprocess.run([sys.executable, "-m", "leader_brain.cli", "fly", "--write-plan", str(plan)],
                   check=True, capture_output=True, timeout=120)
    port = free_udp_ports(1)[0]
    keys = {n: read_key(link_key_path(key_file, n)) for n in range(1, 7)}
    peers = [Peer(n, keys[n]) for n in range(1, 7)]
    posing = Peer(1, keys[3])  # signs as sysid 1 with a follower's key
    with swarm([*peers, posing], port):
        res = _fly(key_file, plan, port)
    assert res.returncode == 0, res.stdout + res.stderr
    assert posing.received == b"", _types(posing.received)
    assert "HEARTBEAT" in _types(peers[0].received)
