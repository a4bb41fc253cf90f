"""One UAV process: one vehicle's physics behind its follower firmware.

The physics is the run's backend (``RunConfig.backend``, ``swarm_sitl.backends``): the env's
kinematic model, or one JSBSim FDM. Its initial state comes with the run's episode
(``RunConfig.episode``).

Sockets, all on 127.0.0.1 UDP: one to the radio medium (air link and, in lockstep, the
clock; ``swarm_sitl.processes.wire``), one ground-station link (``--gcs``, MAVLink), and on the
leader's vehicle (node 0, sysid 1) the companion link to the leader process (MAVLink,
udpin). The vehicle hands the companion its own ODOMETRY and every uplink state delivered
to it; the companion answers with SET_ATTITUDE_TARGET frames that the firmware applies or
sends down the tree. A follower reports its state up as its sensors measure it (``[sensor]``,
``swarm_sitl.model.sensor``: the env's errors for the run's seed); it flies the true one.
What it reports is the backend's ``reported`` state: the true state on the kinematic model;
on JSBSim the true state with the surface loops' reference speed as its speed, not the
measured airspeed (``jsbsim_fdm.JsbsimBackend.reported``), which only the ground station's
telemetry (VFR_HUD) shows. The firmware steers to its setpoints' speed targets from that
same reference speed, and the leader's vehicle hands its leader process its own state the
same way.

Lockstep companion exchange (``decide`` rounds): the vehicle sends the pending frames and
then SYSTEM_TIME (``time_boot_ms`` = simulation ms) as the end marker; the leader process
answers with its setpoints and ends with the same SYSTEM_TIME, echoed. In realtime the
vehicle forwards frames as they arrive and the leader process decides on its own.

A leader process that is gone (its link refused) or hung (lockstep: no answer within half
the radio's ``reply_timeout_s`` of wall time; realtime: silent on simulation time,
``swarm_sitl.processes.faults.Watchdog``) is reported LOST to the radio once; the vehicle flies on
without it, and the firmware's failsafe takes over on simulation time. The tlog is flushed
every decision step, and on SIGTERM the vehicle closes (flushes) everything and exits 143.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import sys
import time
import zlib
from collections.abc import Iterable
from pathlib import Path

from follower_firmware.dec_pilot import write_times
from follower_firmware.failsafe import Mode
from follower_firmware.keys import persist_replay, signing_for, vehicle_key
from follower_firmware.link import (
    AIR_LINK,
    HOST_LINK,
    Link,
    LinkTimeout,
    MavCodec,
    Signing,
    TlogWriter,
    frame_length,
    mavlink,
    open_link,
)
from follower_firmware.messages import VEHICLE_COMPID, pack_air, state_message, unpack_air
from follower_firmware.node import FirmwareNode, NodeOutput
from follower_firmware.params import Home
from follower_firmware.process import process_main
from swarm_sitl.backends import BackendError, VehicleBackend, make_backend
from swarm_sitl.model.radio_model import report_lead_s
from swarm_sitl.model.scenario import firmware_params
from swarm_sitl.model.sensor import FollowerSensor
from swarm_sitl.model.wind import steady_wind_xy_mps
from swarm_sitl.processes import wire
from swarm_sitl.processes.autopilot_link import AutopilotLink
from swarm_sitl.processes.clock import RealtimeClock
from swarm_sitl.processes.dec_host import make_pilot
from swarm_sitl.processes.faults import Watchdog
from swarm_sitl.processes.run_config import HOST, RunConfig

HELLO_PERIOD_S = 0.2
GCS_POLL_LIMIT = 64
"""ground-station datagrams one poll takes at most (a MAVProxy start sends about 30)"""
IDLE_LIMIT_S = 60.0
"""wall seconds without any word from the radio before the vehicle gives up"""


def _single_frame_of(data: bytes, msgid: int) -> bool:
    """Whether a datagram is exactly one MAVLink 2 frame of ``msgid`` (header check only)."""
    return (len(data) >= 10 and data[0] == 0xFD and frame_length(data) == len(data)
            and int.from_bytes(data[7:10], "little") == msgid)


class VehicleError(RuntimeError):
    """This vehicle cannot go on (the radio or the leader process went silent)."""


class Vehicle:
    """The process: model + firmware + sockets."""

    def __init__(self, cfg: RunConfig, node: int) -> None:
        self.cfg = cfg
        self.node_index = node
        self.sysid = node + 1
        sc = cfg.load_scenario()
        self.key_path = Path(cfg.key_file) if cfg.key_file is not None else None
        self.autopilot: AutopilotLink | None = None
        """with --autopilot arduplane|px4: this process is the companion computer and flies
        through the autopilot's serial port (``swarm_sitl.processes.autopilot_link``)"""
        self.model: VehicleBackend
        if cfg.autopilot == "native":
            self.model = make_backend(cfg.backend, sc, cfg.load_episode(), node)
        m = sc.model
        self.fw = FirmwareNode(self.sysid, firmware_params(sc), Home(),
                               self._signing(self.role, AIR_LINK),
                               report_lead_s(sc.comm.radio, m.dt_s, m.substeps)
                               if cfg.clock == "lockstep" else 0.0,
                               relay=sc.comm.variant != "direct",
                               wind_xy_mps=steady_wind_xy_mps(cfg.load_episode()))
        self.pilot = make_pilot(cfg, node, sc, self._signing(self.role, AIR_LINK))
        self.sensor = (FollowerSensor(sc.sensor, cfg.seed, node)
                       if node != 0 and sc.sensor.enabled else None)
        """a follower's sensors: the errors of the states it reports up (``[sensor]``);
        none without sensor noise, so a report is the true state"""
        """with a dec policy: this follower's own actor (``swarm_sitl.processes.dec_host``)"""
        self.command: tuple[float, float] = (0.0, 0.0)
        self.flown: tuple[float, float] = (0.0, 0.0)
        """lockstep with radio delay: the command latched at the last substep boundary"""
        self.physics_s = 0.0
        """lockstep with radio delay: the time the physics has reached"""
        self.chan = wire.Channel(cfg.token_bytes, (HOST, cfg.vehicle_ports[node]), 1 << 21,
                                 peer=(HOST, cfg.radio_port))
        # with a router, all six reach the station from its one address (gcs_router)
        self.gcs: Link = (open_link(f"udpout:{HOST}:{cfg.router_port}",
                                    bind_port=cfg.gcs_ports[node]) if cfg.router_port
                          else open_link(cfg.gcs_url))
        self.tlog = TlogWriter(Path(cfg.log_dir) / f"vehicle{self.sysid}.tlog",
                               cfg.start_epoch_s)
        self.companion: Link | None = None
        # The host's own frames to the companion get a link id of their own: the firmware's
        # frames carry the same (sysid, compid), and one signing stream must only go up.
        self.codec = MavCodec(self.sysid, VEHICLE_COMPID,
                              signing=self._signing(self.role + "-host", HOST_LINK))
        self.to_companion: list[bytes] = []
        self.arrivals: list[tuple[int, int, int, int]] = []
        self.gcs_errors = 0
        self.companion_errors = 0
        """socket errors on the companion link (the leader process not listening)"""
        self.companion_heartbeats = 0
        self.repeats = 0
        """lockstep requests the radio asked again, answered with the same reply"""
        self.tlog_failed = False
        self.leader_gone = False
        """the leader process was reported lost; no more decide exchanges"""
        self.kill_s = min((t for n, t in cfg.kill_at if n == self.sysid), default=None)
        """fault drill: the flight time at which this process SIGKILLs itself"""
        self.mode = self.fw.mode
        self.mode_entered_ms: dict[Mode, int] = {}
        """simulation ms of the latest entry into each mode, for the summary"""
        if node == 0:
            self.companion = open_link(f"udpin:{HOST}:{cfg.companion_port}",
                                       peer=(HOST, cfg.leader_port))
        if cfg.autopilot != "native":
            # after binding the run's ports (they were free when the launcher picked them):
            # this waits for the airframe process to come up
            key = None if self.key_path is None else vehicle_key(self.key_path, self.sysid)
            self.autopilot = AutopilotLink(cfg, node, firmware_params(sc), key)
            self.model = self.autopilot

    @property
    def role(self) -> str:
        """This process's name for its saved signing state."""
        return f"vehicle{self.sysid}"

    def _signing(self, role: str, link_id: int) -> Signing | None:
        return None if self.key_path is None else signing_for(self.key_path, role, link_id)

    # ------------------------------------------------------------------ plumbing
    def _recv_radio(self, timeout_s: float | None) -> wire.Message | None:
        """The radio's next message (None on timeout or if malformed); ``None`` = ready now."""
        if timeout_s is not None and not select.select([self.chan], [], [], timeout_s)[0]:
            return None
        got = self.chan.receive()
        return None if got is None else got[0]

    @property
    def label(self) -> str:
        """Who speaks in this process's error lines."""
        return f"vehicle {self.sysid}"

    def run(self) -> None:
        """Meet the leader process (on the leader's vehicle) and the radio, then fly the run
        on its clock."""
        if self.companion is not None:
            self.wait_for_companion()
        first = self.hello()
        if self.cfg.clock == "lockstep" or first.kind == wire.FINISH:
            self.run_lockstep(first)  # a FINISH before any START: stopped at the start
        else:
            if first.kind != wire.START:
                raise VehicleError(f"expected the radio's START, got {first.kind!r}")
            self.run_realtime(first)

    def wait_for_companion(self) -> None:
        """The leader's vehicle: wait until the leader process has said hello."""
        assert self.companion is not None
        try:
            self.companion.recv(IDLE_LIMIT_S)
        except LinkTimeout as exc:
            raise VehicleError("the leader process never connected to the companion "
                               "link") from exc

    def hello(self) -> wire.Message:
        """Announce ourselves until the radio speaks; return its first message."""
        deadline = time.monotonic() + IDLE_LIMIT_S
        while time.monotonic() < deadline:
            self.chan.send(wire.hello_msg(self.node_index))
            # A hello sent before the radio has bound comes back as a refusal, which wakes
            # select at once: wait out the period anyway instead of spinning on refusals.
            period_end = time.monotonic() + HELLO_PERIOD_S
            while (left := period_end - time.monotonic()) > 0:
                msg = self._recv_radio(left)
                if msg is not None:
                    # refusals while the radio was starting are not bad input
                    self.chan.stats.socket_errors = 0
                    return msg
        raise VehicleError(f"no word from the radio within {IDLE_LIMIT_S:.0f} s")

    def poll_gcs(self, now_s: float) -> None:
        """Feed what the ground station sent since the last poll to the firmware, at most
        :data:`GCS_POLL_LIMIT` datagrams: a flood waits (or overflows the socket's buffer,
        and is dropped by the kernel) instead of holding the vehicle here."""
        for _ in range(GCS_POLL_LIMIT):
            try:
                data = self.gcs.recv(0.0)
            except LinkTimeout:
                return
            except ConnectionRefusedError:
                self.gcs_errors += 1  # no ground station listening: not our problem
                continue
            self.fw.receive_gcs(data, now_s)

    def handle(self, out: NodeOutput, now_s: float) -> list[bytes]:
        """Route the firmware's output; returns the air packets (packed) to transmit."""
        for frame in out.gcs:
            self.tlog.write(frame, now_s)
            try:
                self.gcs.send(frame)
            except ConnectionRefusedError:
                self.gcs_errors += 1  # a ground station that is not listening: fly on
        self.command = out.command
        if self.companion is not None:
            self.to_companion.extend(self.fw.take_uplink())
        return [pack_air(p) for p in out.air]

    def update(self, now_s: float) -> list[bytes]:
        """The firmware's periodic work on the vehicle's state now; the air packets to send."""
        # The firmware shows the ground station the true state (on JSBSim the measured
        # airspeed); it steers from, and reports, the backend's reported state (on JSBSim
        # the loops' reference speed), the report through the sensors' errors if any.
        truth, held = self.model.truth, self.model.reported
        reported = None if self.sensor is None else self.sensor.measure(held)
        air = self.handle(self.fw.update(now_s, truth, self.model.air_data, reported, held),
                          now_s)
        self._note_mode(now_s)
        return air

    def sense(self) -> None:
        """A follower draws this decision step's sensor errors (as the env does, once per
        step after the warm-up, ``swarm_sitl.model.sensor``)."""
        if self.sensor is not None:
            self.sensor.draw()

    def drill(self, now_s: float) -> None:
        """Fault drill (``RunConfig.kill_at``): die as a crash would, at the set time."""
        if self.kill_s is not None and now_s - self.cfg.warmup_s >= self.kill_s - 1e-9:
            self.tlog.flush()
            os.kill(os.getpid(), signal.SIGKILL)

    def flush_tlog(self) -> None:
        """Flush the tlog; say once, in one line, when it could not be written (full disk):
        the vehicle flies on, its tlog kept as flushed so far."""
        self.tlog.flush()
        if self.tlog.error is not None and not self.tlog_failed:
            self.tlog_failed = True
            print(f"vehicle {self.sysid}: tlog {self.tlog.path} kept up to here, no more "
                  f"written: {self.tlog.error.strerror or self.tlog.error}", file=sys.stderr)

    def _note_mode(self, now_s: float) -> None:
        if self.fw.mode != self.mode:
            self.mode = self.fw.mode
            self.mode_entered_ms[self.mode] = int(round(now_s * 1000))

    def report_leader_lost(self, reason: str) -> None:
        """Tell the radio (once) that the leader process is gone; fly on without it."""
        if not self.leader_gone:
            self.leader_gone = True
            print(f"vehicle {self.sysid}: leader process lost: {reason}", file=sys.stderr,
                  flush=True)
            self.chan.send(wire.lost_msg(self.node_index, wire.LEADER_PROCESS, reason))

    def own_state_frame(self, now_s: float) -> bytes:
        """Our ODOMETRY for the companion."""
        return self.codec.encode(state_message(self.model.reported, now_s,
                                               self.fw.params.alt_rel_m))

    def hear(self, packets: Iterable[tuple[int, bytes]], now_s: float) -> None:
        """Hand the firmware what the radio delivered (recording setpoint arrivals)."""
        for sender, data in packets:
            if self.cfg.transit_log:
                self._note_arrival(data)
            self.fw.receive_air(data, sender, now_s)
            if self.pilot is not None:
                self.pilot.hear_air(data, sender)
                for table in self.fw.table_inbox:
                    self.pilot.take_table(table, now_s)
                self.fw.table_inbox.clear()

    def own_decision(self, now_s: float) -> list[bytes]:
        """A dec policy: this follower's actor decides at ``now_s`` on what its radio
        delivered, and the firmware flies the setpoint from then; the air packets to send."""
        assert self.pilot is not None
        self.fw.apply_setpoint(self.pilot.decide(now_s, self.model.reported), now_s)
        return self.update(now_s)

    def _note_arrival(self, data: bytes) -> None:
        try:
            pkt = unpack_air(data)
        except ValueError:
            return
        if pkt.next_hop == self.node_index:
            self.arrivals.append((zlib.crc32(pkt.payload), len(pkt.payload),
                                  time.monotonic_ns(), pkt.hop + 1))

    def counters(self) -> wire.Counters:
        """Firmware counters as plain numbers, and the firmware's mode."""
        fw = self.fw.counters.summary()
        oversize = self.gcs.oversize + (self.companion.oversize if self.companion else 0)
        host_bad = self.chan.stats.total + oversize + self.codec.stats.bad_packets
        entered = {f"{mode.name.lower()}_at_ms": ms for mode, ms in self.mode_entered_ms.items()
                   if mode != Mode.GUIDED}
        own = self.pilot.counters() if self.pilot is not None else {}
        return {**fw, **entered, **own, "mode": self.fw.mode.name, "gcs_errors": self.gcs_errors,
                "companion_errors": self.companion_errors,
                "sim_bad_datagrams": self.chan.stats.total,
                "sim_foreign_datagrams": self.chan.stats.foreign,
                "sim_before_connect_datagrams": self.chan.stats.before_connect,
                "companion_before_connect": (self.companion.before_connect
                                             if self.companion else 0),
                "sim_repeated_requests": self.repeats, "tlog_dropped": self.tlog.dropped,
                "link_oversize": oversize, "bad_packets": fw["bad_packets"] + host_bad}

    def close(self) -> None:
        """Flush logs, save the signing replay state and close sockets."""
        # The launcher's SIGTERM may come while we are already closing: finish the writes.
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        self.tlog.close()
        if self.key_path is not None:
            persist_replay(self.key_path, self.role, self.fw.replay_state())
            persist_replay(self.key_path, self.role + "-host", self.codec.replay_state())
        if self.pilot is not None:
            write_times(Path(self.cfg.log_dir) / f"times_vehicle{self.sysid}.json",
                        self.pilot.times)
        if self.arrivals:
            path = Path(self.cfg.log_dir) / f"transit_vehicle{self.sysid}.json"
            path.write_text(json.dumps(self.arrivals))
        self.gcs.close()
        if self.companion is not None:
            self.companion.close()
        if self.autopilot is not None:
            self.autopilot.close()
        self.chan.close()

    def finish(self) -> None:
        """Tell the radio our counters."""
        self.chan.send(wire.counters_msg(self.node_index, self.counters()))

    # ------------------------------------------------------------------ lockstep
    def companion_exchange(self, now_s: float) -> None:
        """Decide round: states to the leader process, its setpoints back to the firmware."""
        assert self.companion is not None
        frames, self.to_companion = self.to_companion, []
        for frame in frames:
            self._companion_send(frame)
        marker = mavlink.MAVLink_system_time_message(0, int(round(now_s * 1000)))
        self._companion_send(self.codec.encode(marker))
        # Half the radio's patience, so the radio hears of it before it gives up on us.
        wait_s = self.cfg.reply_timeout_s / 2
        deadline = time.monotonic() + wait_s
        while True:
            left = deadline - time.monotonic()
            try:
                data = self.companion.recv(max(0.0, left))
            except ConnectionRefusedError:
                self.companion_errors += 1
                self.report_leader_lost(f"its link was refused at t={now_s:.1f} s (dead)")
                return
            except LinkTimeout:
                self.report_leader_lost(f"no answer at t={now_s:.1f} s within {wait_s:g} s "
                                        "of wall time (hung)")
                return
            if _single_frame_of(data, mavlink.MAVLINK_MSG_ID_SYSTEM_TIME) and any(
                    m.time_boot_ms == marker.time_boot_ms
                    for m in self.codec.parse(data)):
                return  # the end marker is for the exchange, not for the firmware
            self.companion_in(data, now_s)

    def companion_in(self, data: bytes, now_s: float) -> None:
        """Give the firmware a companion datagram, except the companion's own heartbeats.

        The host tracks the companion's liveness; leaving its heartbeats (whose number
        depends on start-up timing) out of the firmware keeps lockstep counters exact.
        """
        if _single_frame_of(data, mavlink.MAVLINK_MSG_ID_HEARTBEAT):
            self.companion_heartbeats += 1
            return
        self.fw.receive_companion(data, now_s)

    def run_lockstep(self, first: wire.Message) -> None:
        """Serve the radio's STEP / ROUND / FINISH requests until FINISH.

        A request asked again (its reply was lost, ``wire``) is answered with the same reply
        again, never acted on twice.
        """
        msg: wire.Message | None = first
        answered: tuple[int, bytes] | None = None
        """the latest request's seq and its reply"""
        early: list[bytes] = []
        """what this UAV's own decision sent (a dec policy), in the step's reply"""
        while True:
            if msg is None:
                msg = self._recv_radio(IDLE_LIMIT_S)
                if msg is None:
                    raise VehicleError(f"no word from the radio for {IDLE_LIMIT_S:.0f} s")
            if answered is not None and msg.seq == answered[0] and msg.kind != wire.FINISH:
                self.chan.send(answered[1])
                self.repeats += 1
                msg = None
                continue
            if msg.kind == wire.FINISH:
                self.finish()
                return
            if msg.kind in (wire.STEP, wire.SUB):
                self.drill(msg.now_s)
            if msg.kind == wire.STEP:
                if self.autopilot is not None:
                    # the autopilot's clock, mode handshake and stream run through the
                    # warm-up too; its airframe holds the physics by itself
                    self.autopilot.fly_to(self.command, msg.now_s)
                    if msg.tick > self.cfg.warmup_ticks:
                        self.sense()
                elif msg.tick > self.cfg.warmup_ticks:
                    if self.pilot is not None:  # decide at t_k, after its traffic, then fly
                        early = self.own_decision(msg.now_s - self.cfg.dt_s)
                    self.model.draw()
                    self.sense()
                    self.model.advance(self.command, self.model.params)
                self.poll_gcs(msg.now_s)
                self.flush_tlog()  # a SIGKILL loses at most one step of telemetry
            elif msg.kind == wire.SUB:
                self._substep(msg)
            elif msg.kind == wire.ROUND:
                self.hear(msg.packets, msg.now_s)
                if msg.decide and self.companion is not None and not self.leader_gone:
                    self.companion_exchange(msg.now_s)
            else:
                msg = None
                continue
            air = early + self.update(msg.now_s)
            early = []
            if msg.kind == wire.SUB or abs(msg.now_s - self.physics_s) < 1e-9:
                # What arrives between boundaries is flown from the next one (causal, and
                # the env's rule); a boundary's own update decides the next substep.
                self.flown = self.command
            reply = wire.reply_msg(msg.tick, self.node_index, self.model.truth, air, msg.seq)
            self.chan.send(reply)
            if msg.seq:
                answered = (msg.seq, reply)
            msg = None

    def _substep(self, msg: wire.Message) -> None:
        """Lockstep with radio delay: one substep of physics under the latched command."""
        p = self.model.params
        if self.autopilot is not None:
            self.autopilot.fly_to(self.flown, msg.now_s)
        elif msg.tick > self.cfg.warmup_ticks:
            if msg.decide:
                self.model.draw()
                self.sense()
            self.model.advance(self.flown, p._replace(dt_s=p.dt_s / p.substeps, substeps=1))
        self.physics_s = msg.now_s
        self.poll_gcs(msg.now_s)

    # ------------------------------------------------------------------ realtime
    def run_realtime(self, start: wire.Message) -> None:
        """Fly on the wall clock from the radio's epoch until FINISH.

        Physics and the firmware's periodic work run every model substep of simulation
        time; physics holds the initial state through the warm-up. Anything that arrives is
        handled at once, and what it makes the firmware send goes out at once.
        """
        clock = RealtimeClock(start.now_s, self.cfg.speedup)
        p = self.model.params
        fine = p._replace(dt_s=p.dt_s / p.substeps, substeps=1)
        warm_ticks = self.cfg.warmup_ticks * p.substeps
        tick = 0
        sources: list[wire.Channel | Link] = [self.chan, self.gcs]
        if self.companion is not None:
            sources.append(self.companion)
        last_word = time.monotonic()
        leader = Watchdog()
        while True:
            next_s = (tick + 1) * fine.dt_s
            # The Link base declares no fileno() (a .tlog replay has none); the vehicle's links
            # are UDP (or serial) links, which do.
            ready = select.select(sources, [], [],  # type: ignore[type-var]
                                  clock.wall_until(next_s))[0]
            now_s = clock.now_s()
            for src in ready:
                if src is self.chan:
                    msg = self._recv_radio(None)
                    last_word = time.monotonic()
                    if msg is None:
                        continue
                    if msg.kind == wire.FINISH:
                        self.finish()
                        return
                    if msg.kind == wire.AIR:
                        self.hear(msg.packets, now_s)
                elif src is self.companion:
                    try:
                        self.companion_in(self.companion.recv(0.0), now_s)
                        leader.feed(now_s, time.monotonic())
                    except (ConnectionRefusedError, LinkTimeout):
                        self.companion_errors += 1  # gone, or only an oversize datagram
                else:
                    self.poll_gcs(now_s)
            if ready:
                self._transmit(self.handle(self.fw.flush(now_s), now_s))
                self._flush_companion()
            if time.monotonic() - last_word > IDLE_LIMIT_S:
                raise VehicleError(f"no word from the radio for {IDLE_LIMIT_S:.0f} s")
            if clock.now_s() < next_s:
                continue
            tick += 1
            self.drill(tick * fine.dt_s)
            flight_tick = tick - warm_ticks
            if flight_tick > 0:
                if (flight_tick - 1) % p.substeps == 0:
                    if self.pilot is not None:
                        self._transmit(self.own_decision((tick - 1) * fine.dt_s))
                    self.model.draw()
                    self.sense()
                self.model.advance(self.command, fine)
            now_s = tick * fine.dt_s
            self._transmit(self.update(now_s))
            self.chan.send(wire.truth_msg(self.node_index, now_s, self.model.truth))
            if self.companion is not None:
                self.to_companion.append(self.own_state_frame(now_s))
                self._flush_companion()
                quiet = leader.silent_s(now_s, time.monotonic())
                if quiet is not None:
                    self.report_leader_lost(f"silent for {quiet:.1f} s of simulation time "
                                            "(hung)")
            if tick % p.substeps == 0:
                self.flush_tlog()  # a SIGKILL loses at most one step of telemetry

    def _transmit(self, air: list[bytes]) -> None:
        """Realtime: what the firmware sends at one instant goes to the radio in one datagram."""
        if air:
            self.chan.send(wire.air_msg(self.node_index, air))

    def _flush_companion(self) -> None:
        if self.companion is None:
            return
        for frame in self.to_companion:
            self._companion_send(frame)
        self.to_companion = []

    def _companion_send(self, frame: bytes) -> None:
        assert self.companion is not None
        try:
            self.companion.send(frame)
        except ConnectionRefusedError:
            self.companion_errors += 1  # the leader process is not (yet, or any more) there


def main(argv: Iterable[str] | None = None) -> int:
    """Entry point: ``python -m swarm_sitl.processes.vehicle --config run.json --node I``."""

    def build(args: argparse.Namespace) -> Vehicle:
        return Vehicle(RunConfig.read(args.config), args.node)

    # The launcher stops us with SIGTERM: exit 128 + 15, as a shell reports it.
    return process_main("one SITL UAV: vehicle backend + firmware", argv, build,
                        errors=(VehicleError, BackendError), node=True,
                        stopped_code=128 + signal.SIGTERM)


if __name__ == "__main__":
    sys.exit(main())
