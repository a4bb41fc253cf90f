"""Clock agreement at a companion's start, and the leader's TIMESYNC answers.

The rules are :mod:`follower_firmware.companion.clock`'s; this is their I/O over the
companion's autopilot port and radio: :meth:`ClockAgreement.acquire` sets the signing
clock before any codec of the companion is built, and on the leader's companion
:meth:`ClockAgreement.answer` answers the followers' TIMESYNC requests in flight.
"""

from __future__ import annotations

import select
import time
from collections.abc import Callable

from follower_firmware.autopilot.base import COMPANION_COMPID
from follower_firmware.companion import clock
from follower_firmware.companion.autopilot_port import AutopilotPort
from follower_firmware.companion.config import CompanionConfig
from follower_firmware.companion.radio import Radio
from follower_firmware.keys import has_link_keys, link_key_path, read_key
from follower_firmware.link import LinkTimeout, MavCodec, Signing, mavlink
from follower_firmware.messages import AirPacket, pack_air, unpack_air
from follower_firmware.signing import set_clock_offset, wall_time_s
from follower_firmware.swarm import NUM_UAVS

GPS_GRACE_S = 3.0
"""``auto``: how long GPS time is waited for before a TIMESYNC answer (or, on the leader,
its own clock) is taken instead"""
TIMESYNC_PERIOD_S = 0.5
TIMESYNC_LINK_ID = 6
"""the signing link id of TIMESYNC frames on the radio"""
TIMESYNC_MSGID = mavlink.MAVLINK_MSG_ID_TIMESYNC


def msgid_of(frame: bytes) -> int | None:
    """The message id of a MAVLink 2 frame, from its header (None if it is not one)."""
    return int.from_bytes(frame[7:10], "little") if len(frame) >= 10 and frame[0] == 0xFD \
        else None


class ClockAgreement:
    """One companion's side of the swarm's clock (module doc)."""

    def __init__(self, cfg: CompanionConfig, port: AutopilotPort, radio: Radio,
                 key: bytes | None, now_s: Callable[[], float]) -> None:
        self.cfg = cfg
        self.port = port
        self.radio = radio
        self.key = key
        self.sysid = cfg.sysid
        self.index = cfg.sysid - 1
        self.now_s = now_s
        """the companion's firmware clock (for the markers that make a SITL autopilot answer)"""
        self.source = ""
        self.offset_s = 0.0
        self.answered = 0
        """TIMESYNC requests answered (the leader's companion)"""
        self.codec = self._codec()

    def _codec(self) -> MavCodec | None:
        """TIMESYNC on the radio, as component 191, signed with the link key; the leader's
        companion signs each answer with the asker's link key (it holds them all)."""
        self.sync_keys: dict[int, bytes] = {}
        """sysid -> the link key its TIMESYNC requests are checked and answered with"""
        if self.key is None or self.cfg.key_file is None:
            return None
        out = self.sync_keys
        if self.cfg.is_leader:
            path = self.cfg.key_file
            for n in range(2, NUM_UAVS + 1):
                if not has_link_keys(path):
                    out[n] = self.key
                elif link_key_path(path, n).exists():
                    out[n] = read_key(link_key_path(path, n))
        return MavCodec(self.sysid, COMPANION_COMPID,
                        signing=Signing(self.key, TIMESYNC_LINK_ID, outgoing=out))

    def acquire(self) -> None:
        """Set the signing clock (module doc of :mod:`.clock`); ClockError on timeout."""
        source = self.cfg.clock_source
        if source == "system":
            self._set("the system clock", 0.0)
            return
        probe = clock.TimesyncProbe()
        want_gps = source in ("auto", "gps")
        want_sync = source == "timesync" or (source == "auto" and not self.cfg.is_leader)
        synced: float | None = None
        start = time.monotonic()
        next_marker = next_request = start
        while (elapsed := time.monotonic() - start) < self.cfg.clock_timeout_s:
            now = time.monotonic()
            if want_gps and now >= next_marker:  # a marker makes the SITL's autopilot answer
                self.port.link.send(self.port.marker(int(round(self.now_s() * 1000))))
                next_marker = now + self.cfg.adapter.period_s
            if want_sync and now >= next_request and self.codec is not None:
                frame = self.codec.encode(probe.request())
                self.radio.send(pack_air(AirPacket(self.index, 0, 255, frame)))
                next_request = now + TIMESYNC_PERIOD_S
            if synced is not None and (not want_gps or elapsed >= GPS_GRACE_S):
                self._set("TIMESYNC with the leader", synced)
                return
            if source == "auto" and self.cfg.is_leader and elapsed >= GPS_GRACE_S:
                self._set("the system clock (leader, no GPS time)", 0.0)
                return
            # The Link base declares no fileno(); these links (UDP, serial, TCP) have one.
            ready = select.select(self._clock_sources(want_gps, want_sync), [], [],  # type: ignore[type-var]
                                  self.cfg.adapter.period_s / 2)[0]
            if self.port.link in ready:
                gps = self._gps_time()
                if gps is not None:
                    self._set("GPS time", clock.offset_from_gps(*gps))
                    return
            if self.radio in ready:
                for data in self._recv_radio():
                    got = self._timesync_answer(data, probe)
                    synced = got if got is not None else synced
        want = {"gps": "GPS time from the autopilot", "timesync": "TIMESYNC answer from "
                "the leader", "auto": "GPS time from the autopilot" + (
                    "" if self.cfg.is_leader else " and no TIMESYNC answer from the leader")}
        raise clock.ClockError(f"no {want[source]} within {self.cfg.clock_timeout_s:g} s")

    def _clock_sources(self, gps: bool, sync: bool) -> list[object]:
        return ([self.port.link] if gps else []) + ([self.radio] if sync else [])

    def _set(self, source: str, offset_s: float) -> None:
        set_clock_offset(offset_s)
        self.source, self.offset_s = source, offset_s

    def _gps_time(self) -> tuple[float, float] | None:
        """(GPS UNIX time, this clock then) from what the port has, None if none yet."""
        try:
            data = self.port.link.recv(0.0)
        except LinkTimeout:
            return None
        system_s = time.time()
        plain = MavCodec(self.sysid, COMPANION_COMPID)
        for frame in self.port.stream.feed(data):
            if not clock.trusted_on_port(frame, self.key):
                continue
            for msg in plain.parse(frame):
                if (msg.get_srcSystem(), msg.get_srcComponent()) != (self.sysid, 1):
                    continue
                gps = clock.gps_unix_s(msg)
                if gps is not None:
                    return gps, system_s
        return None

    def _timesync_answer(self, data: bytes, probe: clock.TimesyncProbe) -> float | None:
        try:
            pkt = unpack_air(data)
        except ValueError:
            return None
        frame = pkt.payload
        if pkt.next_hop != self.index or msgid_of(frame) != TIMESYNC_MSGID or len(frame) < 7 \
                or (frame[5], frame[6]) != (1, COMPANION_COMPID):
            return None
        if self.key is not None and not clock.signature_ok(frame, self.key):
            return None
        for msg in MavCodec(self.sysid, COMPANION_COMPID).parse(frame):
            return probe.answer(msg, time.monotonic(), time.time())
        return None


    def answer(self, pkt: AirPacket) -> None:
        """The leader's companion answers a TIMESYNC request it can check (clock module)."""
        frame = pkt.payload
        asker = frame[5] if len(frame) > 6 else 0
        if not self.cfg.is_leader or self.codec is None or not 2 <= asker <= NUM_UAVS \
                or frame[6] != COMPANION_COMPID or pkt.src_node != asker - 1:
            return
        keys = self.sync_keys
        if asker not in keys or not clock.signature_ok(frame, keys[asker]):
            return
        for msg in MavCodec(self.sysid, COMPANION_COMPID).parse(frame):
            reply = clock.timesync_reply(msg, wall_time_s())
            if reply is not None:
                self.radio.send(pack_air(AirPacket(self.index, asker - 1, 0,
                                                   self.codec.encode(reply, to=asker))))
                self.answered += 1

    def _recv_radio(self) -> list[bytes]:
        try:
            return self.radio.recv(0.0)
        except LinkTimeout:
            return []
