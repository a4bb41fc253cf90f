"""``swarm fly``: the leader process on a real link, after start-up checks.

The runtime is :class:`leader_brain.runtime.leader_process.LeaderProcess`, unchanged: the
same brain, observation, policy and setpoint mapping as in SITL, on any link of
:func:`follower_firmware.link.open_link` (``serial:``, ``udpin:``, ``udpout:``, ``tcp:``;
streams are reassembled into whole frames), as component 191 (MAV_COMP_ID_ONBOARD_COMPUTER)
of system 1, the leader's, signing with the swarm key.

Before the first setpoint, :func:`startup_check` listens to the link and stops with one line
(its own exception type each) on

* a silent link: nothing at all within ``silent_s`` (:class:`SilentLinkTimeout`);
* a peer that sends unsigned frames or signs with another key (:class:`SigningRefused`);
  frames from sysids outside the swarm are only reported (a ground station may be unsigned);
* a sysid clash (:class:`SysidClash`): another component 191 of system 1 (a second leader:
  signing on the leader's signing link id, or sending the leader's heartbeat),
  one (sysid, component) announcing two vehicle types, or one signing stream whose sequence
  numbers interleave like two senders';
* expected sysids not heard within ``heard_s`` of the first word (:class:`HeartbeatTimeout`).
  The leader's link carries the followers' uplink states, not their heartbeats (those go to
  the ground station), so a correctly signed HEARTBEAT *or* ODOMETRY from a sysid counts as
  heard.

A policy for another task, comm variant, observation layout or set of limits is refused by
the policy checks before the link is opened. In lockstep (a SITL leader), the SYSTEM_TIME
markers that arrive during the checks are echoed, without setpoints, so the simulation steps
on while the checks listen.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from follower_firmware.link import COMPANION_LINK, Link, MavCodec, UdpLink, mavlink
from follower_firmware.messages import LEADER_COMPID
from follower_firmware.swarm import NUM_UAVS
from leader_brain.runtime.leader_process import HELLO_PERIOD_S, LeaderProcess
from leader_brain.runtime.mission import Mission

LEADER_SYSID = 1
STREAM_SEQ_WINDOW = 128
"""a frame whose sequence number is behind its stream's last by less than this went back"""
CLASH_MIN_BACKWARD = 3
CLASH_BACKWARD_SHARE = 0.25
"""a stream whose sequence goes back this often (and at least CLASH_MIN_BACKWARD times) has
two senders: reordering on a radio link is far rarer"""
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED


class StartupError(Exception):
    """A start-up check failed; the message is the one line to print."""


class SilentLinkTimeout(StartupError, TimeoutError):
    """Nothing arrived on the link within the allowed time."""


class HeartbeatTimeout(StartupError, TimeoutError):
    """Some expected sysids were not heard within the allowed time."""


class SysidClash(StartupError):
    """Two senders use one system (and component) id."""


class SigningRefused(StartupError):
    """A peer of the swarm sends unsigned frames or signs with another key."""


@dataclass(frozen=True)
class FlightPlan:
    """What the leader flies: the mission and the episode's geometry.

    Read from a plan file (``swarm fly --write-plan``) or from a SITL run's ``leader.json``.
    """

    mission: Mission
    target: tuple[float, float, float]
    obstacle: tuple[float, float, float]
    ref_heading_rad: float
    comm_variant: str = "protocol"

    def to_json(self) -> str:
        """The plan as JSON."""
        return json.dumps({"mission": json.loads(self.mission.to_json()),
                           "target": list(self.target), "obstacle": list(self.obstacle),
                           "ref_heading_rad": self.ref_heading_rad,
                           "comm_variant": self.comm_variant}, indent=2)

    @classmethod
    def read(cls, path: Path) -> FlightPlan:
        """Parse a plan file; ValueError (one line) if it is not one."""
        try:
            data = json.loads(Path(path).read_text())
            return cls(Mission.from_json(json.dumps(data["mission"])),
                       _triple(data["target"]), _triple(data["obstacle"]),
                       float(data["ref_heading_rad"]),
                       str(data.get("comm_variant", "protocol")))
        except OSError as exc:
            raise ValueError(f"{path}: cannot read the plan ({exc.strerror})") from exc
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{path}: not a flight plan ({type(exc).__name__}: {exc})") from exc


def _triple(v: Any) -> tuple[float, float, float]:
    a, b, c = (float(x) for x in v)
    return a, b, c


@dataclass
class _Stream:
    last_seq: int
    transitions: int = 0
    backward: int = 0
    recent: deque[bytes] = field(default_factory=lambda: deque(maxlen=STREAM_SEQ_WINDOW))
    """the stream's latest frames: a copy of one (a replay, a radio's duplicate) is neither
    forward nor back, so a stranger replaying frames cannot fake a clash"""


@dataclass
class PeerWatch:
    """What the start-up check learns from every frame on the link (see the module doc)."""

    key: bytes | None
    expect: frozenset[int]
    keys: Mapping[int, bytes] | None = None
    """with keys per link: sysid -> the key its frames must be signed with"""
    heard: set[int] = field(default_factory=set)
    kinds: dict[tuple[int, int], set[tuple[int, int]]] = field(default_factory=dict)
    """(sysid, compid) -> the (MAV_TYPE, MAV_AUTOPILOT) pairs its heartbeats announced"""
    streams: dict[tuple[int, int, int], _Stream] = field(default_factory=dict)
    unsigned: dict[int, int] = field(default_factory=dict)
    bad_key: dict[int, int] = field(default_factory=dict)
    frames: int = 0
    markers: int = 0
    """lockstep markers echoed, without setpoints, while the check listened"""

    def __post_init__(self) -> None:
        self._diag = MavCodec(LEADER_SYSID, LEADER_COMPID)  # no key: sees every frame

    def observe(self, data: bytes, accepted: Iterable[mavlink.MAVLink_message]) -> None:
        """Account for one datagram: ``accepted`` is what the leader's own codec let in."""
        ok = {bytes(m.get_msgbuf()) for m in accepted}
        for msg in self._diag.parse(data):
            self.frames += 1
            buf = bytes(msg.get_msgbuf())
            sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
            signed = bool(buf[2] & _SIGNED)
            refused = self.key is not None and buf not in ok
            # Only what the key vouches for (accepted, or a genuine frame refused as a replay)
            # can show a clash: a stranger's unsigned or wrongly signed frames cannot.
            if not refused or self._refused(sysid, buf, signed):
                self._sequence((sysid, compid, buf[-13] if signed else -1), msg.get_seq(),
                               buf)
                if (sysid, compid) == (LEADER_SYSID, LEADER_COMPID) \
                        and self._leader_like(msg, buf):
                    raise SysidClash(f"another component {LEADER_COMPID} of system "
                                     f"{LEADER_SYSID} is on the link (a second leader? this "
                                     "one must be alone)")
            if refused:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                seen = self.kinds.setdefault((sysid, compid), set())
                seen.add((int(msg.type), int(msg.autopilot)))
                if len(seen) > 1:
                    raise SysidClash(f"sysid {sysid} component {compid} announces two vehicle "
                                     f"types {sorted(seen)}: two vehicles share the sysid")
            if kind in ("HEARTBEAT", "ODOMETRY"):
                self.heard.add(sysid)

    @staticmethod
    def _leader_like(msg: mavlink.MAVLink_message, buf: bytes) -> bool:
        """Whether a frame from (1, 191) is another leader's: signed on the leader's own
        signing link, or announcing itself with the leader's heartbeat. The leader UAV's own
        companion firmware may share (1, 191) on another signing link."""
        if buf[2] & _SIGNED:
            return buf[-13] == COMPANION_LINK
        return (msg.get_type() == "HEARTBEAT"
                and (msg.type, msg.autopilot) == (mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                                  mavlink.MAV_AUTOPILOT_INVALID))

    def _refused(self, sysid: int, buf: bytes, signed: bool) -> bool:
        """Count a refused frame by why; whether it was genuinely signed (a replay)."""
        assert self.key is not None
        if not signed:
            self.unsigned[sysid] = self.unsigned.get(sysid, 0) + 1
            return False
        key = self.key if self.keys is None else self.keys.get(sysid, b"")
        if hashlib.sha256(key + buf[:-6]).digest()[:6] != buf[-6:]:
            self.bad_key[sysid] = self.bad_key.get(sysid, 0) + 1
            return False
        return True
        # a correctly signed frame refused as a replay says nothing about the sender's set-up

    def _sequence(self, key: tuple[int, int, int], seq: int, buf: bytes) -> None:
        st = self.streams.get(key)
        if st is None:
            self.streams[key] = st = _Stream(seq)
            st.recent.append(buf)
            return
        if buf in st.recent:
            return
        st.recent.append(buf)
        back = (st.last_seq - seq) % 256
        if back == 0:
            return  # a duplicate (radios duplicate): neither forward nor back
        st.transitions += 1
        st.backward += int(back < STREAM_SEQ_WINDOW)
        st.last_seq = seq
        if (st.backward >= CLASH_MIN_BACKWARD
                and st.backward >= CLASH_BACKWARD_SHARE * st.transitions):
            raise SysidClash(f"sysid {key[0]} component {key[1]}: its frames' sequence numbers "
                             f"interleave ({st.backward} of {st.transitions} went back): two "
                             "senders share the id")

    def check_signing(self) -> None:
        """SigningRefused if a swarm member's frames were refused for their signature, and
        none of its own passed (then the refused ones are a stranger's, not its set-up)."""
        ours = (self.expect | {LEADER_SYSID}) - self.heard
        for sysid in sorted(ours & set(self.unsigned)):
            raise SigningRefused(f"sysid {sysid} sends unsigned frames ({self.unsigned[sysid]} "
                                 "refused): give it the swarm key (docs/deployment.md, keys)")
        for sysid in sorted(ours & set(self.bad_key)):
            raise SigningRefused(f"sysid {sysid} signs with another key ({self.bad_key[sysid]} "
                                 "frames refused): give it this swarm key (swarm key show-id "
                                 "on both sides must match)")

    def strangers(self) -> list[int]:
        """Sysids outside the swarm whose frames were refused (reported, not fatal)."""
        return sorted((set(self.unsigned) | set(self.bad_key)) - self.expect - {LEADER_SYSID})


def _can_send(link: Link) -> bool:
    # a plain udpin link learns its peer from the first datagram it hears
    return not isinstance(link, UdpLink) or link.peer is not None


def _ranges(ids: Iterable[int]) -> str:
    return ", ".join(str(i) for i in sorted(ids))


def startup_check(proc: LeaderProcess, expect: frozenset[int], silent_s: float,
                  heard_s: float, listen_s: float, lockstep: bool, key: bytes | None,
                  keys: Mapping[int, bytes] | None = None) -> PeerWatch:
    """Listen until every expected sysid is heard and nothing is wrong (module doc), for at
    least ``listen_s`` after the first word (a clash shows only over several frames).

    ``heard_s`` and ``listen_s`` run on the wall clock, in lockstep on simulation time (the
    markers' ``time_boot_ms``); ``silent_s`` on the wall clock: before the first word, and
    between any two datagrams. Heartbeats go out every HELLO_PERIOD_S until the first word,
    then at 1 Hz; the states heard are kept by ``proc``'s brain.
    """
    watch = PeerWatch(key, expect, keys)
    link = proc.link
    last_rx = time.monotonic()
    next_hello = last_rx
    first: float | None = None
    """when the first word came, on the check's clock"""
    sim_s: float | None = None
    """the latest lockstep marker's simulation time"""
    while True:
        now = time.monotonic()
        if now >= next_hello and _can_send(link):
            link.send(proc.heartbeat_frame())
            next_hello = now + (HELLO_PERIOD_S if first is None else 1.0)
        if now - last_rx > silent_s:
            raise SilentLinkTimeout(
                f"the link {link.url} is silent: nothing received in {silent_s:g} s "
                f"({'wiring, URL, baud rate, peer running?' if first is None else 'it stopped'})")
        clock = sim_s if lockstep else now
        if first is None and clock is not None and watch.frames:
            first = clock
        if first is not None and clock is not None:
            watch.check_signing()
            if not lockstep and expect <= watch.heard and clock - first >= listen_s:
                return watch
            if clock - first > heard_s:
                missing = expect - watch.heard
                raise HeartbeatTimeout(
                    f"no heartbeat or state from sysid {_ranges(missing)} within {heard_s:g} s "
                    f"(heard: {_ranges(watch.heard) or 'none'}); check their sysids, links "
                    "and that they fly this swarm's key")
        data = proc.recv_early(max(0.0, min(next_hello - time.monotonic(), 0.2)))
        if data is None:
            continue
        last_rx = time.monotonic()
        msgs = proc.codec.parse(data)
        watch.observe(data, msgs)
        rest = proc.take_messages(msgs)
        for i, msg in enumerate(rest):
            if not (lockstep and msg.get_type() == "SYSTEM_TIME"):
                continue
            sim_s = msg.time_boot_ms / 1000.0
            first = sim_s if first is None else first
            if expect <= watch.heard and sim_s - first >= listen_s:
                watch.check_signing()
                proc.pending = rest[i:]  # the leader decides on this very marker
                return watch
            watch.markers += 1
            link.send(proc.codec.encode(mavlink.MAVLink_system_time_message(
                0, msg.time_boot_ms)))


def expected_sysids(spec: str) -> frozenset[int]:
    """Parse ``--expect`` (``1-6``, ``1,2,4``); ValueError if a sysid is outside the swarm."""
    out: set[int] = set()
    for part in spec.split(","):
        lo, sep, hi = part.strip().partition("-")
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise ValueError(f"--expect {spec!r}: expected sysids like 1-6 or 1,2,4")
        out.update(range(int(lo), int(hi if sep else lo) + 1))
    if not out or not out <= set(range(1, NUM_UAVS + 1)):
        raise ValueError(f"--expect {spec!r}: sysids must be within 1..{NUM_UAVS}")
    return frozenset(out)
