"""The firmware of one UAV: protocol relay, setpoints, failsafe, telemetry and GCS answers.

:class:`FirmwareNode` is clock-agnostic and does no I/O: the host (the SITL vehicle process,
or real hardware glue) passes simulation seconds and bytes in, and transmits what comes out.

Inputs:

* :meth:`FirmwareNode.receive_air` -- one radio packet (air envelope, see
  :mod:`follower_firmware.messages`) and the index of the node that transmitted it.
* :meth:`FirmwareNode.receive_gcs` -- one datagram from a ground station.
* :meth:`FirmwareNode.receive_companion` -- one datagram from the onboard companion computer
  (on the leader's vehicle: the leader process). Setpoints for this vehicle are applied;
  setpoints for another follower are routed down the tree.

Outputs: everything to transmit is queued. :meth:`FirmwareNode.update` runs the periodic
work (failsafe, inner loop, telemetry, own uplink) and returns the queue in a
:class:`NodeOutput`; :meth:`FirmwareNode.flush` returns the queue without periodic work, so a
host can forward relays right after a ``receive_*`` call with no added latency. Calling
``update`` twice at the same ``now_s`` emits the periodic messages once; the second call
picks up setpoints that arrived in between (the lockstep order is: update, exchange, update,
integrate).

Uplink (every ``uplink_period_s``): a follower sends its own ODOMETRY to its parent
(broadcast when it has none yet, so its neighbours can learn it; and once more at once, with
the state of the latest update, when it first finds a parent), and forwards uplink frames
addressed to it from children to its parent, unchanged. The leader's node (sysid 1) is the
root: uplink frames that reach it, and its own ODOMETRY, are appended to
:attr:`FirmwareNode.uplink_inbox` (raw frames; decode with
:func:`~follower_firmware.messages.decode_state`, drain with :meth:`FirmwareNode.take_uplink`).
The root broadcasts its own ODOMETRY as a beacon only when it sent nothing for 1.5 periods
(at boot, or when the leader process is silent), so followers can find it before any
setpoint flows.

Ground station (:class:`follower_firmware.gcs.GroundStation` answers it, by the rules of
:mod:`follower_firmware.gcs`): parameters (list, read, set; a refused set is answered with
the value in force and its reason; the whole list also follows every heartbeat), mission
download (home alone) and upload (refused at once with a MISSION_ACK), MAVLink FTP (the
parameter file),
TIMESYNC, REQUEST_DATA_STREAM, and the commands REQUEST_MESSAGE (HEARTBEAT, the streamed
telemetry, HOME_POSITION, AUTOPILOT_VERSION), GET_HOME_POSITION,
REQUEST_AUTOPILOT_CAPABILITIES, SET/GET_MESSAGE_INTERVAL; DO_REPOSITION, DO_SET_MODE and
SET_MODE are denied with the reason (setpoints and the failsafe timeline set the mode), any
other command is UNSUPPORTED. Every answer goes to the ground-station link with its own
sequence counter (the air link has another).

With a decentralized policy the leader process sends each follower its table of the swarm
(a TUNNEL, ``follower_firmware.dec_pilot``) instead of a setpoint: it is routed down the tree
exactly as a setpoint is, and at its target it is queued in :attr:`FirmwareNode.table_inbox`
for the host, whose own actor decides and hands the firmware its setpoint
(:meth:`FirmwareNode.apply_setpoint`).

Setpoints carry the leader's decision time (``time_boot_ms``): one older than the setpoint
held is dropped (``stale_setpoints``: the radio reordered them), the held one heard again is
ignored (``duplicate_setpoints``), so a duplicated or late setpoint never replaces a newer
one nor stretches its hold (a sender that stamps 0 is taken as it comes). With radio delay
the host passes ``report_lead_s``: followers then report that long before each decision
instant (``swarm_sitl.model.radio_model``).

Signing (a node built with a :class:`~follower_firmware.link.Signing`): every frame it sends
is signed; the air and companion links take signed frames only; the ground-station link also
takes unsigned frames, but answers them only when they read. An unsigned write (PARAM_SET,
a setpoint, a command, a stream rate, a mission upload or mode change) is refused with its
ack (DENIED) where it has one, a STATUSTEXT that says why, and counted in
``refused_unsigned``. Setpoints are flown or
relayed only from the leader process's ids (sysid 1, ``LEADER_COMPID``); others count in
``refused_source``. One codec checks all three links, so a frame recorded on one link is a
replay on every other.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from follower_firmware import gcs, telemetry
from follower_firmware.failsafe import Failsafe, Mode
from follower_firmware.link import GCS_LINK, MavCodec, Signing, is_relay_only, mavlink
from follower_firmware.messages import (
    LEADER_COMPID,
    VEHICLE_COMPID,
    AirPacket,
    Setpoint,
    setpoint_from_message,
    state_from_message,
    state_message,
    thrust_of,
    unpack_air,
)
from follower_firmware.params import PARAM_ORDER, FirmwareParams, Home
from follower_firmware.protocol import UNREACHABLE, NodeProtocol
from follower_firmware.setpoint import inner_loop
from follower_firmware.swarm import LEADER, NUM_UAVS
from follower_firmware.telemetry import NodeCounters

HEARTBEAT_PERIOD_S = gcs.HEARTBEAT_PERIOD_S
_HB = mavlink.MAVLINK_MSG_ID_HEARTBEAT
_SLACK_S = 1e-6  # a host's float clock may land just short of a due time
_DOWNLINK = ("SET_ATTITUDE_TARGET", "TUNNEL")
"""what the leader process sends down the tree: setpoints, and a dec policy's tables"""


class NodeOutput(NamedTuple):
    """What one call hands back to the host."""

    air: list[AirPacket]
    """radio packets to transmit (pack with :func:`~follower_firmware.messages.pack_air`)"""
    gcs: list[bytes]
    """MAVLink frames for the ground station"""
    command: tuple[float, float]
    """(a_v_mps2, alpha_phi_radps2) for the vehicle model from now on"""


class _Schedule:
    """A periodic emission on simulation time that skips, never bursts, when late."""

    def __init__(self) -> None:
        self.next_s: float | None = None

    def due(self, now_s: float, period_s: float) -> bool:
        if period_s <= 0:
            return False
        if self.next_s is None or now_s >= self.next_s - _SLACK_S:
            base = now_s if self.next_s is None else self.next_s
            self.next_s = base + period_s
            if self.next_s <= now_s:
                self.next_s = now_s + period_s
            return True
        return False


class FirmwareNode:
    """One UAV's firmware; ``sysid`` = node index + 1, component 1."""

    def __init__(self, sysid: int, params: FirmwareParams, home: Home,
                 signing: Signing | None = None, report_lead_s: float = 0.0,
                 relay: bool = True, wind_xy_mps: tuple[float, float] | None = None) -> None:
        """``relay`` false flies the ``direct`` comm variant: no relaying for others;
        ``wind_xy_mps`` is the wind the host knows (x east, y north), reported as WIND."""
        if not 1 <= sysid <= NUM_UAVS:
            raise ValueError(f"sysid must be 1..{NUM_UAVS} (node index + 1), got {sysid}")
        self.sysid = sysid
        self.index = sysid - 1
        self.params = params
        self.home = home
        self.wind_xy_mps = wind_xy_mps
        self.counters = NodeCounters()
        self._codec = MavCodec(sysid, VEHICLE_COMPID, signing=signing)
        # Telemetry is signed on a link id of its own, so a ground station's copy of it,
        # replayed, can never overtake the air frames of the same stream.
        # With keys per link it is signed with the ground key: a ground station holds that
        # one only.
        self._gcs_codec = MavCodec(sysid, VEHICLE_COMPID, signing=None if signing is None
                                   else dataclasses.replace(
                                       signing, key=signing.ground or signing.key,
                                       link_id=GCS_LINK, store=None))
        self.counters.parse = self._codec.stats
        self.protocol = NodeProtocol(self.index, params.nbr_timeout_s, relay=relay)
        self.failsafe = Failsafe()
        self.uplink_inbox: list[bytes] = []
        self.table_inbox: list[mavlink.MAVLink_message] = []
        """the leader's tables for this UAV (a dec policy, ``follower_firmware.dec_pilot``)"""
        self._air_out: list[AirPacket] = []
        self._gcs_out: list[bytes] = []
        self._setpoint: Setpoint | None = None
        self._setpoint_s = -math.inf
        self._command = (0.0, 0.0)
        self._last_tx_s = -math.inf
        self._last_state: tuple[float, np.ndarray] | None = None
        """(time_s, state) of the latest update, for telemetry between updates"""
        self._last_report: tuple[float, np.ndarray] | None = None
        """(time_s, state as measured) of the latest update, for an uplink sent between
        updates"""
        self._last_air: telemetry.AirData | None = None
        self._sched: dict[int | str, _Schedule] = {
            k: _Schedule() for k in (*gcs.STREAMED, "uplink")}
        self._ground = gcs.GroundStation(self, signing=signing is not None)
        self._setpoint_ms = -1
        """the held setpoint's time_boot_ms: an older one is never flown"""
        if report_lead_s > 0 and not self.is_root:
            # Followers report report_lead_s before each decision instant (the multiples of
            # the period), so their states are in by the decision despite radio delay; the
            # leader's own state needs no radio.
            self._sched["uplink"].next_s = params.uplink_period_s - report_lead_s

    @property
    def is_root(self) -> bool:
        """True for the leader's vehicle."""
        return self.index == LEADER

    @property
    def mode(self) -> Mode:
        """Current flight mode."""
        return self.failsafe.mode

    def phase_uplink(self, now_s: float) -> None:
        """Report at the multiples of the uplink period on the firmware's clock from now on.

        A host whose clock is shared by the swarm (``swarm follower``: the agreed clock)
        calls it once before flying, so every follower's state is sampled at the same
        instants and the leader decides on one fresh round, as the SITL's firmware, which
        all start at time 0, does by itself."""
        period = self.params.uplink_period_s
        if period > 0:
            self._sched["uplink"].next_s = math.ceil(now_s / period) * period

    def replay_state(self) -> tuple[int, dict[tuple[int, int, int], int]]:
        """The signing replay state to persist across restarts (see ``MavCodec``)."""
        sent, streams = self._codec.replay_state()
        return max(sent, self._gcs_codec.replay_state()[0]), streams

    # ----------------------------------------------------------------- inputs
    def receive_air(self, data: bytes, sender_node: int, now_s: float) -> None:
        """Handle one radio packet transmitted by node index ``sender_node``."""
        try:
            pkt = unpack_air(data)
        except ValueError:
            self.counters.bad_envelopes += 1
            return
        if sender_node == self.index or not 0 <= sender_node < NUM_UAVS:
            self.counters.bad_envelopes += 1
            return
        joined = self.protocol.hop >= UNREACHABLE
        self.protocol.hear(sender_node, pkt.hop, now_s)
        if joined and self.protocol.parent is not None and self._last_report is not None:
            # Just found a path: report at once instead of a period later, so a tree of
            # depth d forms within one period rather than d.
            self._send_own_state(*self._last_report)
        if pkt.next_hop is not None and pkt.next_hop != self.index:
            self.counters.overheard += 1
            return
        for msg in self._codec.parse(pkt.payload, relay=True):
            kind = msg.get_type()
            if kind == "ODOMETRY":
                self._uplink_in(msg, sender_node, pkt.next_hop is None, now_s)
            elif kind in _DOWNLINK:
                self._downlink_in(msg, sender_node, now_s)
            else:
                self.counters.dropped_unexpected += 1

    def receive_gcs(self, data: bytes, now_s: float) -> None:
        """Handle one datagram from a ground station; answers are queued for the GCS."""
        for msg in self._codec.parse(data, allow_unsigned=True):
            self._ground.receive(msg, now_s)

    def receive_companion(self, data: bytes, now_s: float) -> None:
        """Handle one datagram from the onboard companion (the leader process on sysid 1)."""
        for msg in self._codec.parse(data, relay=True):
            if msg.get_type() in _DOWNLINK and msg.target_system != self.sysid:
                self._downlink_in(msg, None, now_s)
            elif not self._unchecked(msg):
                self._ground.receive(msg, now_s)

    def _unchecked(self, msg: mavlink.MAVLink_message) -> bool:
        """Whether ``msg`` passed only to be relayed (keys per link: its signer's key is not
        ours), where it would be acted on here: then it is refused as badly signed."""
        if is_relay_only(msg):
            self.counters.parse.bad_signature += 1
            return True
        return False

    # ---------------------------------------------------------------- outputs
    def update(self, now_s: float, state: np.ndarray,
               air: telemetry.AirData | None = None,
               reported: np.ndarray | None = None,
               held: np.ndarray | None = None) -> NodeOutput:
        """Advance to ``now_s`` with the vehicle's true ``state`` (6,) and, from an airframe
        simulation, its ``air`` data for telemetry; ``held`` is the state the inner loop
        steers from and the uplink reports (the true state by default; on an airframe its
        surface loops' reference speed in place of the measured airspeed, which the
        telemetry keeps); ``reported`` is the state its uplink reports, as its sensors
        measure it (``held`` by default); see the module doc."""
        if not now_s >= 0:
            raise ValueError(f"simulation time must be >= 0, got {now_s}")
        p = self.params
        self._last_state = (now_s, np.array(state, dtype=float))
        own = self._last_state if held is None else (now_s, np.array(held, dtype=float))
        self._last_report = (own if reported is None
                             else (now_s, np.array(reported, dtype=float)))
        self._last_air = air
        self.protocol.expire(now_s)
        changed = self.failsafe.update(now_s, p)
        if changed is not None:
            self._announce(changed)
        self._command = inner_loop(self.mode, self._setpoint, self._setpoint_s, now_s, own[1], p)
        if self._sched[_HB].due(now_s, self._ground.rates.period_s(_HB, HEARTBEAT_PERIOD_S)):
            self.send_gcs(telemetry.heartbeat(self.mode))
            # The parameter list follows every heartbeat: MAVProxy 1.8.75 first asks for
            # parameters 1 s after a vehicle's first frame (its 1 Hz check in
            # modules/mavproxy_param.py, ParamState.fetch_check), but takes PARAM_VALUEs it
            # did not ask for; so a station has them with the first heartbeat it hears.
            for pid in PARAM_ORDER:
                self.send_gcs(telemetry.param_value(p, pid))
        rates = self._ground.rates
        for ids in (telemetry.FAST_IDS, telemetry.SLOW_IDS):
            due = {mid for mid in ids
                   if self._sched[mid].due(now_s, rates.period_s(mid, self.default_period_s(mid)))}
            if due:  # build only what is due: update runs at every physics substep
                for msg in self._telemetry(ids, now_s, state, air):
                    if msg.get_msgId() in due:
                        self.send_gcs(msg)
        if self._sched["uplink"].due(now_s, p.uplink_period_s):
            self._send_own_state(*self._last_report)
        return self.flush(now_s)

    def flush(self, now_s: float) -> NodeOutput:
        """Hand over queued packets (relays, answers) and the current command."""
        air, self._air_out = self._air_out, []
        gcs, self._gcs_out = self._gcs_out, []
        if air:
            self._last_tx_s = now_s
        return NodeOutput(air, gcs, self._command)

    def take_uplink(self) -> list[bytes]:
        """Drain :attr:`uplink_inbox` (root only has entries)."""
        out, self.uplink_inbox = self.uplink_inbox, []
        return out

    # ---------------------------------------------------------------- helpers
    def _send_air(self, next_hop: int | None, frame: bytes) -> None:
        self._air_out.append(AirPacket(self.index, next_hop, self.protocol.hop, frame))

    def send_gcs(self, msg: mavlink.MAVLink_message) -> None:
        """Queue ``msg`` for the ground station, on the ground-station link's codec."""
        self._gcs_out.append(self._gcs_codec.encode(msg))

    def set_params(self, params: FirmwareParams) -> None:
        """Put ``params`` in force (a ground station's PARAM_SET)."""
        self.params = params
        self.protocol.neighbour_timeout_s = params.nbr_timeout_s

    def default_period_s(self, msgid: int) -> float:
        """The period a streamed message has unless a ground station set another."""
        if msgid == _HB:
            return HEARTBEAT_PERIOD_S
        sr_field = gcs.SR_FIELD_OF.get(msgid)
        hz = getattr(self.params, sr_field) if sr_field is not None else -1.0
        if hz < 0:  # no stream-rate parameter set: the message's TELEM_HZ / STATUS_HZ
            hz = self.params.telem_hz if msgid in telemetry.FAST_IDS else self.params.status_hz
        return 1.0 / hz if hz else 0.0

    def _telemetry(self, ids: tuple[int, ...], now_s: float, state: np.ndarray,
                   air: telemetry.AirData | None) -> list[mavlink.MAVLink_message]:
        if ids == telemetry.FAST_IDS:
            return telemetry.fast_telemetry(now_s, state, self._command, self.params,
                                            self.home, air)
        return telemetry.slow_telemetry(now_s, state, self.counters, self.params, self.home,
                                        self.protocol.hop, air,
                                        thrust_of(self._command[0], self.params),
                                        self.wind_xy_mps)

    def message_now(self, msgid: int, now_s: float) -> mavlink.MAVLink_message | None:
        """The message ``msgid`` as of now, for REQUEST_MESSAGE; None if not one we send."""
        if msgid == _HB:
            return telemetry.heartbeat(self.mode)
        if msgid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return telemetry.autopilot_version(self.sysid)
        if msgid == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            return telemetry.home_position(self.home, now_s)
        ids = next((g for g in (telemetry.FAST_IDS, telemetry.SLOW_IDS) if msgid in g), None)
        if ids is None or self._last_state is None:
            return None
        msgs = self._telemetry(ids, *self._last_state, self._last_air)
        return next((m for m in msgs if m.get_msgId() == msgid), None)

    def _announce(self, mode: Mode) -> None:
        if mode == Mode.GUIDED:
            text, sev = "mode GUIDED: setpoints resumed", mavlink.MAV_SEVERITY_INFO
        else:
            self.counters.failsafe_events = self.failsafe.events
            limit = self.params.fs_short_s if mode == Mode.FBWB \
                else self.params.fs_long_s
            text = f"mode {mode.name}: no setpoint for {limit:g} s"
            sev = mavlink.MAV_SEVERITY_WARNING
        self._ground.say(self._ground.speaker.say(text, sev))
        self.send_gcs(telemetry.heartbeat(mode))

    def _send_own_state(self, now_s: float, state: np.ndarray) -> None:
        frame = self._codec.encode(state_message(state, now_s, self.params.alt_rel_m))
        if self.is_root:
            self.uplink_inbox.append(frame)
            # Setpoints flow every period; only a longer silence (boot, a silent leader
            # process) needs a beacon, and never one per period on top of the setpoints.
            if now_s - self._last_tx_s >= 1.5 * self.params.uplink_period_s \
                    and not self._air_out:
                self._send_air(None, frame)
        else:
            self._send_air(self.protocol.parent, frame)

    def _uplink_in(self, msg: mavlink.MAVLink_message, via: int, broadcast: bool,
                   now_s: float) -> None:
        origin = msg.get_srcSystem() - 1
        if origin == self.index or not 0 <= origin < NUM_UAVS:
            self.counters.dropped_unexpected += 1
            return
        if self.is_root:
            try:
                state_from_message(msg)
            except ValueError:
                self.counters.rejected_states += 1
                return
            self.protocol.note_uplink(origin, via, now_s)
            self.uplink_inbox.append(bytes(msg.get_msgbuf()))
            self.counters.uplink_delivered += 1
            return
        if broadcast:
            # A parentless neighbour's beacon: only the root takes it (learned via hear()).
            self.counters.overheard += 1
            return
        self.protocol.note_uplink(origin, via, now_s)
        parent = self.protocol.parent
        if parent is None:
            self.counters.dropped_no_route += 1
        elif parent == via:
            self.counters.dropped_loop += 1
        else:
            self._send_air(parent, bytes(msg.get_msgbuf()))
            self.counters.relayed_up += 1

    def from_leader(self, msg: mavlink.MAVLink_message) -> bool:
        """Whether ``msg`` comes from the leader process's ids; others count as refused."""
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (LEADER + 1, LEADER_COMPID):
            return True
        self.counters.refused_source += 1
        return False

    def _downlink_in(self, msg: mavlink.MAVLink_message, via: int | None, now_s: float) -> None:
        if not self.from_leader(msg):
            return
        if msg.target_system == self.sysid:
            if self._unchecked(msg):  # ours: signed with our own link key, or refused
                return
            if msg.get_type() == "TUNNEL":
                self.table_inbox.append(msg)  # the host's own actor reads it
            else:
                self.apply_setpoint(msg, now_s)
            return
        target = msg.target_system - 1
        if not 0 <= target < NUM_UAVS or target == LEADER:
            self.counters.dropped_wrong_sysid += 1
            return
        nxt = self.protocol.next_hop_down(target)
        if nxt is None:
            self.counters.dropped_no_route += 1
        elif nxt == via:
            self.counters.dropped_loop += 1
        else:
            self._send_air(nxt, bytes(msg.get_msgbuf()))
            self.counters.relayed_down += 1

    def apply_setpoint(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        """Fly the setpoint ``msg`` unless it is invalid, stale or the held one again."""
        sp = setpoint_from_message(msg, self.params)
        if sp is None:
            self.counters.rejected_setpoints += 1
            return
        stamp = int(msg.time_boot_ms)
        if stamp > 0:  # a sender that stamps nothing (0) is taken as it comes
            if stamp < self._setpoint_ms:
                self.counters.stale_setpoints += 1
                return
            if stamp == self._setpoint_ms and sp == self._setpoint:
                self.counters.duplicate_setpoints += 1
                return
            self._setpoint_ms = stamp
        self.counters.setpoints_applied += 1
        self._setpoint, self._setpoint_s = sp, now_s
        changed = self.failsafe.on_setpoint(now_s)
        if changed is not None:
            self._announce(changed)
