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

Setpoints carry the leader's decision time (``time_boot_ms``): one older than the setpoint
held is dropped (``stale_setpoints``: the radio reordered them), the held one heard again is
ignored (``duplicate_setpoints``), so a duplicated or late setpoint never replaces a newer
one nor stretches its hold. With radio delay the host passes ``report_lead_s``: own states
then go up that long before each decision instant (``swarm_sitl.radio_model``).

Signing (a node built with a :class:`~follower_firmware.link.Signing`): every frame it sends
is signed; the air and companion links take signed frames only; the ground-station link also
takes unsigned frames, but answers them only when they read (parameter reads and lists,
mission count, heartbeat and autopilot-version requests). An unsigned write (PARAM_SET, a
setpoint, a command or mode change) is refused with a STATUSTEXT that says why and counted in
``refused_unsigned``. Setpoints are flown or relayed only from the leader process's ids
(sysid 1, ``LEADER_COMPID``); others count in ``refused_source``. One codec checks all three
links, so a frame recorded on one link is a replay on every other.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from follower_firmware import telemetry
from follower_firmware.failsafe import Failsafe, Mode
from follower_firmware.link import GCS_LINK, MavCodec, Signing, is_signed, mavlink
from follower_firmware.messages import (
    LEADER_COMPID,
    VEHICLE_COMPID,
    AirPacket,
    Setpoint,
    setpoint_from_message,
    state_from_message,
    state_message,
    unpack_air,
)
from follower_firmware.params import PARAM_ORDER, FirmwareParams, Home
from follower_firmware.protocol import UNREACHABLE, NodeProtocol
from follower_firmware.setpoint import inner_loop
from follower_firmware.swarm import LEADER, NUM_UAVS
from follower_firmware.telemetry import NodeCounters

HEARTBEAT_PERIOD_S = 1.0
_READ_ONLY = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "MISSION_REQUEST_LIST",
                        "HEARTBEAT", "SYSTEM_TIME", "REQUEST_DATA_STREAM"})
"""ground-station messages that change nothing on the vehicle (COMMAND_* is checked by
command: only requests for a message are read-only)"""
_READ_COMMANDS = frozenset({mavlink.MAV_CMD_REQUEST_MESSAGE,
                            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES})
_SLACK_S = 1e-6  # a host's float clock may land just short of a due time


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
                 signing: Signing | None = None, report_lead_s: float = 0.0) -> None:
        if not 1 <= sysid <= NUM_UAVS:
            raise ValueError(f"sysid must be 1..{NUM_UAVS} (node index + 1), got {sysid}")
        self.sysid = sysid
        self.index = sysid - 1
        self.params = params
        self.home = home
        self.counters = NodeCounters()
        self._codec = MavCodec(sysid, VEHICLE_COMPID, signing=signing)
        # Telemetry is signed on a link id of its own, so a ground station's copy of it,
        # replayed, can never overtake the air frames of the same stream.
        self._gcs_codec = MavCodec(sysid, VEHICLE_COMPID, signing=None if signing is None
                                   else dataclasses.replace(signing, link_id=GCS_LINK))
        self.counters.parse = self._codec.stats
        self.protocol = NodeProtocol(self.index, params.nbr_timeout_s)
        self.failsafe = Failsafe()
        self.uplink_inbox: list[bytes] = []
        self._air_out: list[AirPacket] = []
        self._gcs_out: list[bytes] = []
        self._setpoint: Setpoint | None = None
        self._setpoint_s = -math.inf
        self._command = (0.0, 0.0)
        self._last_tx_s = -math.inf
        self._last_state: tuple[float, np.ndarray] | None = None
        """(time_s, state) of the latest update, for an uplink sent between updates"""
        self._sched = {k: _Schedule() for k in ("hb", "fast", "slow", "uplink")}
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
        if joined and self.protocol.parent is not None and self._last_state is not None:
            # Just found a path: report at once instead of a period later, so a tree of
            # depth d forms within one period rather than d.
            self._send_own_state(*self._last_state)
        if pkt.next_hop is not None and pkt.next_hop != self.index:
            self.counters.overheard += 1
            return
        for msg in self._codec.parse(pkt.payload):
            kind = msg.get_type()
            if kind == "ODOMETRY":
                self._uplink_in(msg, sender_node, pkt.next_hop is None, now_s)
            elif kind == "SET_ATTITUDE_TARGET":
                self._downlink_in(msg, sender_node, now_s)
            else:
                self.counters.dropped_unexpected += 1

    def receive_gcs(self, data: bytes, now_s: float) -> None:
        """Handle one datagram from a ground station; answers are queued for the GCS."""
        for msg in self._codec.parse(data, allow_unsigned=True):
            self._gcs_in(msg, now_s)

    def receive_companion(self, data: bytes, now_s: float) -> None:
        """Handle one datagram from the onboard companion (the leader process on sysid 1)."""
        for msg in self._codec.parse(data):
            if msg.get_type() == "SET_ATTITUDE_TARGET" and msg.target_system != self.sysid:
                self._downlink_in(msg, None, now_s)
            else:
                self._gcs_in(msg, now_s)

    # ---------------------------------------------------------------- outputs
    def update(self, now_s: float, state: np.ndarray,
               air: telemetry.AirData | None = None) -> NodeOutput:
        """Advance to ``now_s`` with the vehicle's true ``state`` (6,) and, from an airframe
        simulation, its ``air`` data for telemetry; see the module doc."""
        if not now_s >= 0:
            raise ValueError(f"simulation time must be >= 0, got {now_s}")
        p = self.params
        self._last_state = (now_s, np.array(state, dtype=float))
        self.protocol.expire(now_s)
        changed = self.failsafe.update(now_s, p)
        if changed is not None:
            self._announce(changed)
        self._command = inner_loop(self.mode, self._setpoint, self._setpoint_s, now_s, state, p)
        if self._sched["hb"].due(now_s, HEARTBEAT_PERIOD_S):
            self._to_gcs(telemetry.heartbeat(self.mode))
        if self._sched["fast"].due(now_s, 1.0 / p.telem_hz if p.telem_hz else 0.0):
            for msg in telemetry.fast_telemetry(now_s, state, self._command, p, self.home,
                                                air):
                self._to_gcs(msg)
        if self._sched["slow"].due(now_s, 1.0 / p.status_hz if p.status_hz else 0.0):
            for msg in telemetry.slow_telemetry(now_s, state, self.counters, p, self.home,
                                                 self.protocol.hop, air):
                self._to_gcs(msg)
        if self._sched["uplink"].due(now_s, p.uplink_period_s):
            self._send_own_state(now_s, state)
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

    def _to_gcs(self, msg: mavlink.MAVLink_message) -> None:
        self._gcs_out.append(self._gcs_codec.encode(msg))

    def _announce(self, mode: Mode) -> None:
        if mode == Mode.OFFBOARD:
            text, sev = "mode OFFBOARD: setpoints resumed", mavlink.MAV_SEVERITY_INFO
        else:
            self.counters.failsafe_events = self.failsafe.events
            limit = self.params.fs_short_s if mode == Mode.FAILSAFE_LEVEL \
                else self.params.fs_long_s
            text = f"mode {mode.name}: no setpoint for {limit:g} s"
            sev = mavlink.MAV_SEVERITY_WARNING
        self._to_gcs(telemetry.statustext(text, sev))
        self._to_gcs(telemetry.heartbeat(mode))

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

    def _may_change(self, msg: mavlink.MAVLink_message) -> bool:
        """Whether a GCS message may be acted on; refuses (and says so) unsigned writes."""
        kind = msg.get_type()
        if not self._codec.signing or is_signed(msg) or kind in _READ_ONLY or (
                kind in ("COMMAND_LONG", "COMMAND_INT") and msg.command in _READ_COMMANDS):
            return True
        self.counters.refused_unsigned += 1
        self._to_gcs(telemetry.statustext(f"refused {kind}: unsigned",
                                          mavlink.MAV_SEVERITY_WARNING))
        return False

    def _from_leader(self, msg: mavlink.MAVLink_message) -> bool:
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (LEADER + 1, LEADER_COMPID):
            return True
        self.counters.refused_source += 1
        return False

    def _downlink_in(self, msg: mavlink.MAVLink_message, via: int | None, now_s: float) -> None:
        if not self._from_leader(msg):
            return
        if msg.target_system == self.sysid:
            self._apply_setpoint(msg, now_s)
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

    def _apply_setpoint(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        sp = setpoint_from_message(msg, self.params)
        if sp is None:
            self.counters.rejected_setpoints += 1
            return
        stamp = int(msg.time_boot_ms)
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

    def _gcs_in(self, msg: mavlink.MAVLink_message, now_s: float) -> None:
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.sysid):
            self.counters.dropped_wrong_sysid += 1
            return
        if getattr(msg, "target_component", 0) not in (0, VEHICLE_COMPID):
            self.counters.ignored += 1  # for another component of this system
            return
        if not self._may_change(msg):
            return
        kind = msg.get_type()
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "PARAM_REQUEST_LIST":
            for pid in PARAM_ORDER:
                self._to_gcs(telemetry.param_value(self.params, pid))
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(msg)
        elif kind == "PARAM_SET":
            self._param_set(msg)
        elif kind == "MISSION_REQUEST_LIST":
            self._to_gcs(mavlink.MAVLink_mission_count_message(
                target_system=src[0], target_component=src[1], count=0,
                mission_type=msg.mission_type))
        elif kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._command_in(msg, src)
        elif kind == "SET_ATTITUDE_TARGET":
            if target == self.sysid and self._from_leader(msg):
                self._apply_setpoint(msg, now_s)
            elif target == self.sysid:
                self._to_gcs(telemetry.statustext("refused setpoint: not from the leader",
                                                  mavlink.MAV_SEVERITY_WARNING))
            else:
                self.counters.dropped_wrong_sysid += 1
        else:
            self.counters.ignored += 1

    def _param_read(self, msg: mavlink.MAVLink_message) -> None:
        if 0 <= msg.param_index < len(PARAM_ORDER):
            pid = PARAM_ORDER[msg.param_index]
        elif msg.param_id in PARAM_ORDER:
            pid = msg.param_id
        else:
            self.counters.ignored += 1
            return
        self._to_gcs(telemetry.param_value(self.params, pid))

    def _param_set(self, msg: mavlink.MAVLink_message) -> None:
        pid = msg.param_id
        if pid not in PARAM_ORDER:
            self._to_gcs(telemetry.statustext(f"PARAM_SET: unknown {pid}"[:50],
                                              mavlink.MAV_SEVERITY_WARNING))
            return
        try:
            self.params = self.params.with_param(pid, msg.param_value)
        except ValueError as err:
            self._to_gcs(telemetry.statustext(f"PARAM_SET rejected: {err}"[:50],
                                              mavlink.MAV_SEVERITY_WARNING))
        self.protocol.neighbour_timeout_s = self.params.nbr_timeout_s
        # The answer carries the value now in force, whether or not the set was accepted.
        self._to_gcs(telemetry.param_value(self.params, pid))

    def _command_in(self, msg: mavlink.MAVLink_message, src: tuple[int, int]) -> None:
        result = mavlink.MAV_RESULT_UNSUPPORTED
        # param1 is a float on the wire: NaN or inf must not reach int()
        requested = int(msg.param1) if math.isfinite(msg.param1) else -1
        wants_version = (
            (msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE
             and requested == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            or msg.command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)
        if wants_version:
            result = mavlink.MAV_RESULT_ACCEPTED
        elif msg.command == mavlink.MAV_CMD_REQUEST_MESSAGE \
                and requested == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            result = mavlink.MAV_RESULT_ACCEPTED
            self._to_gcs(telemetry.heartbeat(self.mode))
        self._to_gcs(mavlink.MAVLink_command_ack_message(
            command=msg.command, result=result, progress=0, result_param2=0,
            target_system=src[0], target_component=src[1]))
        if wants_version:
            self._to_gcs(telemetry.autopilot_version(self.sysid))
