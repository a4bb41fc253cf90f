"""``swarm follower``'s loop: the follower firmware between its autopilot and the radio.

Start-up, each step with its own timeout and error:

1. the signing clock (:mod:`.clock`): GPS time from the autopilot, else TIMESYNC with the
   leader (the leader's companion: GPS, else its own clock), then
   :func:`~follower_firmware.signing.set_clock_offset`; only then are codecs built, so
   their replay floors and first stamps are on the agreed clock;
2. ``SETUP_SIGNING`` to the autopilot, then its telemetry until the estimate has attitude,
   the GPS position (placed from the shared home) and airspeed.

The firmware's clock is the swarm's: the agreed signing clock (UNIX seconds), advanced by the
monotonic clock from the moment of agreement. Every companion's firmware then stamps its
states (``ODOMETRY``) on one clock, which is what ``swarm fly`` ages and predicts them by; a
companion's own start time means nothing to the others. (Each MAVLink ``time_boot_ms`` is
that clock in ms modulo 2^32, as every firmware message already wraps it.) Until then it
is the process's uptime, which the ``SYSTEM_TIME`` markers to the autopilot keep using.

Then, every ``AdapterConfig.period_s`` (0.1 s), at its multiples on that clock: the
firmware's periodic work runs on the autopilot's reported state, and the adapter's setpoints
for the command it gives now go to the autopilot; whatever arrives in between (radio packets, the
ground station, on the leader's companion ``swarm fly``'s setpoints) is handled at once, and
what it makes the firmware send goes out at once. The leader's companion hands ``swarm fly``
the uplink and its own ODOMETRY every step, and answers TIMESYNC requests on the radio.
"""

from __future__ import annotations

import math
import select
import sys
import time

import numpy as np

from follower_firmware.autopilot import make_adapter
from follower_firmware.autopilot.base import COMPANION_COMPID
from follower_firmware.autopilot.estimate import TelemetryEstimate
from follower_firmware.companion.autopilot_port import COMPANION_LINK_ID, AutopilotPort
from follower_firmware.companion.config import CompanionConfig
from follower_firmware.companion.radio import Radio, open_radio
from follower_firmware.companion.sync import TIMESYNC_MSGID, ClockAgreement, msgid_of
from follower_firmware.framing import FramedLink
from follower_firmware.keys import (
    persist_replay,
    signing_for,
    vehicle_key,
)
from follower_firmware.link import (
    AIR_LINK,
    HOST_LINK,
    Link,
    LinkTimeout,
    MavCodec,
    SerialLink,
    Signing,
    TcpLink,
    open_link,
)
from follower_firmware.messages import (
    VEHICLE_COMPID,
    pack_air,
    state_message,
    unpack_air,
)
from follower_firmware.node import FirmwareNode, NodeOutput
from follower_firmware.signing import wall_time_s

AUTOPILOT_TIMEOUT_S = 30.0
"""seconds for the autopilot's first complete telemetry"""
AUTOPILOT_SILENT_S = 2.0
"""in flight: the autopilot silent this long is said on stderr (once, and when it is back):
the state reported to the leader is then the last one heard"""


class CompanionError(RuntimeError):
    """The companion cannot start or go on (one line)."""


def open_autopilot_link(url: str) -> Link:
    """The autopilot's port: ``serial:DEV:BAUD``, ``tcp:HOST:PORT`` (a client), or
    ``udp:HOST:PORT`` (datagrams to and only from that address: ``SETUP_SIGNING`` carries
    the key, so it never goes to whoever sent last)."""
    scheme, _, rest = url.partition(":")
    return open_link(f"udpout:{rest}" if scheme == "udp" else url)


class Companion:
    """One UAV's companion (module doc); :meth:`run` until stopped, then :meth:`close`."""

    def __init__(self, cfg: CompanionConfig) -> None:
        self.cfg = cfg
        self.sysid = cfg.sysid
        self.index = cfg.sysid - 1
        self.key = None if cfg.key_file is None else vehicle_key(cfg.key_file, self.sysid)
        adapter = make_adapter(cfg.autopilot, self.sysid, cfg.firmware, cfg.adapter)
        self.port = AutopilotPort(open_autopilot_link(cfg.autopilot_link), adapter,
                                  TelemetryEstimate(np.zeros(6), cfg.home), self.key)
        self.radio: Radio = open_radio(cfg.radio.link, cfg.radio.peers, cfg.radio.broadcast)
        self.gcs = None if cfg.gcs_link is None else self._open(cfg.gcs_link, cfg.gcs_peer)
        self.leader = None if cfg.leader_link is None else self._open(cfg.leader_link)
        self.t0 = time.monotonic()
        self.fw: FirmwareNode | None = None
        self.host: MavCodec | None = None
        self.command = (0.0, 0.0)
        self.send_errors = 0
        """datagrams a ground station or swarm fly that was not listening refused"""
        self.heard_s = 0.0
        """when the autopilot was last heard (firmware seconds)"""
        self.autopilot_silent = False
        self.late_max_s = 0.0
        """the latest a step ran after its time (a loaded machine shows here)"""
        self.swarm_offset_s = 0.0
        """firmware clock minus uptime: the agreed clock's reading at uptime 0 (module doc)"""
        self.sync = ClockAgreement(cfg, self.port, self.radio, self.key, self.uptime_s)

    @staticmethod
    def _open(url: str, peer: tuple[str, int] | None = None) -> Link:
        link = open_link(url, peer=peer)
        # Serial and TCP are byte streams: the firmware parses whole frames only.
        return FramedLink(link) if isinstance(link, SerialLink | TcpLink) else link

    @property
    def label(self) -> str:
        """Who speaks in this process's error lines."""
        return f"swarm follower {self.sysid}"

    def uptime_s(self) -> float:
        """Seconds since start (the autopilot's markers, this process's log lines)."""
        return time.monotonic() - self.t0

    def now_s(self) -> float:
        """The firmware's clock: the swarm's agreed clock once set, else the uptime."""
        return time.monotonic() - self.t0 + self.swarm_offset_s

    def _marker_ms(self) -> int:
        return int(round(self.uptime_s() * 1000))

    def run(self) -> None:
        """Agree the clock, meet the autopilot, then fly until stopped."""
        self.sync.acquire()
        # one clock for every companion's firmware (module doc), set before anything flies
        self.swarm_offset_s = wall_time_s() - self.uptime_s()
        print(f"{self.label}: signing clock from {self.sync.source} (offset "
              f"{self.sync.offset_s:+.3f} s)", flush=True)
        signing = None if self.cfg.key_file is None else signing_for(
            self.cfg.key_file, self.role, AIR_LINK)
        self.fw = FirmwareNode(self.sysid, self.cfg.firmware, self.cfg.home, signing)
        if self.leader is not None:
            self.host = MavCodec(self.sysid, VEHICLE_COMPID, signing=None
                                 if self.cfg.key_file is None else
                                 signing_for(self.cfg.key_file, self.role + "-host", HOST_LINK))
        # A new codec for the port: the clock it signs on is the agreed one now.
        self.port.codec = MavCodec(self.sysid, COMPANION_COMPID, signing=None if self.key is None
                                   else Signing(self.key, COMPANION_LINK_ID))
        self.port.setup_signing()
        self.wait_for_autopilot()
        print(f"{self.label}: {self.cfg.autopilot} on {self.cfg.autopilot_link} reporting; "
              f"radio {self.cfg.radio.link}; flying", flush=True)
        self.loop()

    @property
    def role(self) -> str:
        """The name of this process's saved signing state (that of the UAV's firmware)."""
        return f"vehicle{self.sysid}"

    def wait_for_autopilot(self) -> None:
        """Markers and the adapter's heartbeat until the estimate is complete."""
        deadline = time.monotonic() + AUTOPILOT_TIMEOUT_S
        while not self.port.estimate.complete:
            left = deadline - time.monotonic()
            if left <= 0:
                raise CompanionError(
                    f"the autopilot on {self.cfg.autopilot_link} sent no complete telemetry "
                    f"(ATTITUDE, GLOBAL_POSITION_INT, VFR_HUD from system {self.sysid}, "
                    f"signed) within {AUTOPILOT_TIMEOUT_S:g} s")
            self.port.link.send(self.port.marker(self._marker_ms()))
            try:
                self.port.feed(self.port.link.recv(min(left, self.cfg.adapter.period_s)),
                               self.now_s())
            except LinkTimeout:
                continue

    # ------------------------------------------------------------------ flight
    def loop(self) -> None:
        """The flight loop (module doc); returns only by an exception (SIGTERM: SystemExit)."""
        assert self.fw is not None
        period = self.cfg.adapter.period_s
        sources: list[object] = [self.port.link, self.radio]
        sources += [s for s in (self.gcs, self.leader) if s is not None]
        self.heard_s = self.now_s()
        # Steps at the multiples of the period on the swarm's clock, uplink at those of the
        # decision step: every companion samples its state at the same instants.
        next_s = math.ceil(self.heard_s / period) * period
        self.fw.phase_uplink(next_s)
        while True:
            ready = select.select(sources, [], [],  # type: ignore[type-var]
                                  max(0.0, next_s - self.now_s()))[0]
            now_s = self.now_s()
            for src in ready:
                self._receive(src, now_s)
            if ready:
                self._route(self.fw.flush(now_s), now_s)
            if now_s < next_s:
                continue
            self.late_max_s = max(self.late_max_s, now_s - next_s)
            self._step(now_s)
            next_s += period
            if next_s <= now_s:  # late (a loaded machine): skip, never burst, keep the phase
                next_s += math.ceil((now_s - next_s) / period + 1e-9) * period

    def _step(self, now_s: float) -> None:
        """The firmware's work on the autopilot's latest state, then the adapter flies the
        command it gives now (no step late); the leader's companion reports to swarm fly."""
        assert self.fw is not None
        self._watch_autopilot(now_s)
        est = self.port.estimate
        self._route(self.fw.update(now_s, est.state, est.air_data), now_s)
        self.port.step(now_s, self.command, marker_ms=self._marker_ms())
        if self.leader is not None and self.host is not None:
            self._to_leader(self.host.encode(state_message(
                est.state, now_s, self.cfg.firmware.alt_rel_m)))

    def _watch_autopilot(self, now_s: float) -> None:
        silent = now_s - self.heard_s > AUTOPILOT_SILENT_S
        if silent != self.autopilot_silent:
            self.autopilot_silent = silent
            what = (f"silent for {AUTOPILOT_SILENT_S:g} s: reporting its last state" if silent
                    else "heard again")
            print(f"{self.label}: autopilot {what} (t={self.uptime_s():.1f} s)", file=sys.stderr,
                  flush=True)

    def _receive(self, src: object, now_s: float) -> None:
        assert self.fw is not None
        if src is self.port.link:
            try:
                if self.port.feed(self.port.link.recv(0.0), now_s):
                    self.heard_s = now_s
            except LinkTimeout:
                pass  # woken for nothing (a datagram dropped for size)
            return
        if src is self.radio:
            for data in self._recv_radio():
                self._air_in(data, now_s)
            return
        link = self.gcs if src is self.gcs else self.leader
        assert link is not None
        try:
            data = link.recv(0.0)
        except LinkTimeout:
            return  # woken for nothing (a datagram dropped for size)
        except ConnectionRefusedError:
            self.send_errors += 1  # an earlier datagram to a peer not listening
            return
        if src is self.gcs:
            self.fw.receive_gcs(data, now_s)
        else:
            self.fw.receive_companion(data, now_s)

    def _recv_radio(self) -> list[bytes]:
        try:
            return self.radio.recv(0.0)
        except LinkTimeout:
            return []

    def _air_in(self, data: bytes, now_s: float) -> None:
        """A radio packet: a TIMESYNC request for the leader's companion, else the firmware's
        (our own broadcast heard back on a broadcast mesh is dropped)."""
        assert self.fw is not None
        try:
            pkt = unpack_air(data)
        except ValueError:
            self.fw.receive_air(data, 0, now_s)  # counted there as a bad envelope
            return
        if pkt.src_node == self.index:
            return
        if msgid_of(pkt.payload) == TIMESYNC_MSGID:
            self.sync.answer(pkt)
            return
        self.fw.receive_air(data, pkt.src_node, now_s)

    def _route(self, out: NodeOutput, now_s: float) -> None:
        assert self.fw is not None
        self.command = out.command
        for pkt in out.air:
            self.radio.send(pack_air(pkt))
        if self.gcs is not None:
            for frame in out.gcs:
                self._send(self.gcs, frame)
        if self.leader is not None:
            for frame in self.fw.take_uplink():
                self._to_leader(frame)

    def _to_leader(self, frame: bytes) -> None:
        assert self.leader is not None
        self._send(self.leader, frame)

    def _send(self, link: Link, frame: bytes) -> None:
        try:
            link.send(frame)
        except ConnectionRefusedError:
            self.send_errors += 1  # not listening (yet, or any more): fly on

    # ------------------------------------------------------------------ end
    def report(self) -> str:
        """One line of counters for the exit."""
        if self.fw is None:
            return f"{self.label}: stopped before flying"
        c = self.fw.counters.summary()
        return (f"{self.label}: mode {self.fw.mode.name}, autopilot mode "
                f"{self.port.adapter.autopilot_mode}, setpoints {c['setpoints_applied']}, relayed "
                f"{c['relayed_up']} up {c['relayed_down']} down, "
                f"bad packets {c['bad_packets'] + self.port.codec.stats.bad_packets}, "
                f"radio strangers {self.radio.strangers}, timesync answered "
                f"{self.sync.answered}, steps late by up to {self.late_max_s * 1000:.0f} ms")

    def close(self) -> None:
        """Save the signing replay state, close every link; the counters line on stdout."""
        print(self.report(), flush=True)
        if self.cfg.key_file is not None and self.fw is not None:
            persist_replay(self.cfg.key_file, self.role, self.fw.replay_state())
            if self.host is not None:
                persist_replay(self.cfg.key_file, self.role + "-host", self.host.replay_state())
        for link in (self.port, self.radio, self.gcs, self.leader):
            if link is not None:
                link.close()
        sys.stdout.flush()
