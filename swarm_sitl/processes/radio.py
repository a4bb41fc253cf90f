"""The radio medium process: range-limited, lossy air link between the six vehicles.

Every air packet a vehicle transmits comes here (one transmission). Who hears it, and
when, is the medium's (``swarm_sitl.processes.medium``): each other UAV closer than
``d_com`` to the sender *at that moment*, by true positions the vehicles report over the
simulator's side channel, minus the radio model's losses (``swarm_sitl.model.radio_model``,
on the radio's own seeded stream; the Gilbert-Elliott link states run on simulation time).
A unicast packet whose next hop is out of range or lost counts as dropped. The radio also
judges the flight (``swarm_sitl.processes.summary``) and writes the summary and the tracks.

Clocks (``swarm_sitl.processes.clock``):

* ``lockstep``: the radio is the clock (:meth:`Radio.run_lockstep`). Per decision step k it
  runs every vehicle's physics to t_k (one ``STEP``; with radio delay, ``comm.latency_s``
  and ``comm.jitter_s``, a ``SUB`` per physics substep), delivering each copy in the air at
  its own simulation time in between, judges the flight, then delivers what is due by t_k
  and asks the leader's vehicle to consult the leader process (``decide``), whose downlink
  goes the same way. Without delay every copy is due the instant it is sent: the traffic
  goes round at t_k until no packet is in flight. With delay this is the timing the env
  models. Nothing advances until every addressed process has answered, so the flight
  depends only on the seed.
* ``realtime``: packets are forwarded as they arrive, each transmission after its delay of
  wall time scaled by the speed-up, and the flight is judged at each decision instant from
  the latest reported positions.

Faults (``swarm_sitl.processes.faults``): a process reported LOST (by the launcher: it died; by the
leader's vehicle: the leader process went silent), or a vehicle that stops answering
(lockstep: within ``reply_timeout_s`` of wall time; realtime: silent on simulation time), is
dropped: nothing waits for it or is delivered to it, and the judge leaves it out. The
others fly on. Once the leader process (or vehicle 1) is lost, the run goes on for the
firmware's ``fs_long_s`` plus a step of simulation time, so every vehicle is seen to reach
failsafe and loiter, then ends. SIGTERM (from the launcher, on the user's Ctrl-C) stops the
run where it is. Every ending collects the vehicles' counters and writes the summary.
"""

from __future__ import annotations

import argparse
import errno
import gc
import json
import math
import os
import select
import signal
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from types import FrameType
from typing import TypeAlias

import numpy as np

from follower_firmware.params import FirmwareParams
from follower_firmware.process import PORT_TAKEN_EXIT, guard_stderr
from follower_firmware.swarm import NUM_UAVS
from swarm_sitl.model.outcome import Outcome
from swarm_sitl.processes import wire
from swarm_sitl.processes.clock import RealtimeClock
from swarm_sitl.processes.faults import (
    LostProcess,
    Watchdog,
    leader_gone,
    process_name,
    run_end,
)
from swarm_sitl.processes.medium import SAME_INSTANT_S, Medium, Schedule
from swarm_sitl.processes.run_config import HOST, RunConfig
from swarm_sitl.processes.summary import (
    FlightJudge,
    FlightSummary,
    RadioStats,
    merge_tlogs,
    write_summary,
    write_tracks,
)

MAX_ROUNDS = 32
"""air-traffic rounds at one instant before the radio declares a relay loop"""
FINISH_WAIT_S = 2.0
READY_TIMEOUT_S = 60.0
"""wall seconds the vehicles (and through vehicle 1, the leader process) may take to start"""
START_DELAY_S = 0.1
RESEND_S = 0.2
"""lockstep: wall seconds before a request not answered is asked again"""

Copy: TypeAlias = tuple[int, int, bytes]
"""lockstep: one copy in the air, (receiver, sender, air packet)"""


class RadioError(RuntimeError):
    """The run cannot continue (every vehicle lost, traffic never settles)."""


class Interrupted(Exception):
    """SIGTERM arrived: stop the run where it is, then write everything."""

    def __init__(self, signame: str) -> None:
        super().__init__(signame)
        self.signame = signame


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise Interrupted(signal.Signals(signum).name)


class Radio:
    """The radio process: one UDP socket to every vehicle on HOST."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.scenario = cfg.load_scenario()
        setup = cfg.load_episode().setup
        self.pos_m = setup.state[0, :, :2].astype(float).copy()
        self.states = setup.state[0].astype(float).copy()
        self.judge = FlightJudge(self.scenario, setup, cfg.end_on == "comm_failure",
                                 cfg.warmup_s)
        self.medium = Medium(self.scenario.comm.d_com_m, self.scenario.comm.radio, cfg.seed)
        self.addr = [(HOST, p) for p in cfg.vehicle_ports]
        self.node_of = {addr: node for node, addr in enumerate(self.addr)}
        self.chan = wire.Channel(cfg.token_bytes, (HOST, cfg.radio_port), 1 << 22)
        self.counters: dict[int, wire.Counters] = {}
        self.flight_start_wall = time.monotonic()
        """wall time at flight step 0 (after the warm-up): the realtime factor's origin"""
        self.launcher_addr = (HOST, cfg.launcher_port)
        self.lost: dict[int, LostProcess] = {}
        """processes (node index or LEADER_PROCESS) dropped from the run"""
        self.now_s = 0.0
        """simulation (firmware) time, for the fault records"""
        self.interrupted: str | None = None
        self.failure: str | None = None
        self.seq = 0
        """the latest lockstep request's number (``wire``)"""
        self.resent = 0
        """lockstep requests asked again (not answered within RESEND_S)"""
        # fs_long_s is the firmware's own, not the scenario's (firmware_params keeps it)
        self.leader_grace_s = FirmwareParams().fs_long_s + cfg.dt_s
        """simulation seconds the run goes on after the leader is lost (module doc)"""

    @property
    def alive(self) -> list[int]:
        """The vehicles still in the run, in index order."""
        return [n for n in range(NUM_UAVS) if n not in self.lost]

    def note_lost(self, subject: int, reason: str) -> None:
        """Drop a process from the run (once), saying so in the radio's log."""
        if subject in self.lost:
            return
        self.lost[subject] = LostProcess(subject, self.now_s, reason)
        print(f"radio: {process_name(subject)} lost at t={self.now_s:.1f} s: {reason}",
              file=sys.stderr, flush=True)
        if not self.alive:
            raise RadioError("every vehicle is lost")

    def leader_grace_over(self) -> bool:
        """The leader was lost long enough ago for every vehicle to be loitering."""
        cut = leader_gone(self.lost)
        return cut is not None and self.now_s >= cut.t_s + self.leader_grace_s

    def _take(self, msg: wire.Message) -> None:
        """A message that is not an answer awaited: counters, or a process lost."""
        if msg.kind == wire.COUNTERS:
            self.counters[msg.node] = msg.counters or {}
        elif msg.kind == wire.LOST:
            self.note_lost(msg.subject, msg.text)

    def wait_ready(self, timeout_s: float = READY_TIMEOUT_S) -> None:
        """Wait for a HELLO from every vehicle (they repeat it until answered)."""
        ready: set[int] = set()
        deadline = time.monotonic() + timeout_s
        while not set(self.alive) <= ready:
            left = deadline - time.monotonic()
            if left <= 0:
                missing = sorted(set(self.alive) - ready)
                raise RadioError(f"vehicle(s) {missing} never came up within "
                                 f"{timeout_s:.0f} s")
            if select.select([self.chan], [], [], left)[0]:
                msg = self._recv()
                if msg is not None and msg.kind == wire.HELLO:
                    ready.add(msg.node)
                elif msg is not None:
                    self._take(msg)

    def start_realtime(self) -> float:
        """Fix simulation time 0 shortly ahead and tell every vehicle; returns the epoch."""
        epoch = time.monotonic() + START_DELAY_S
        for node in self.alive:
            self.chan.send(wire.start_msg(epoch), self.addr[node])
        return epoch

    # ---------------------------------------------------------------- lockstep
    def _rpc(self, requests: dict[int, bytes], tick: int) -> dict[int, wire.Message]:
        """Send each live vehicle its request and wait until all of them have answered.

        Each call numbers its requests afresh (``wire`` module doc); one not answered within
        :data:`RESEND_S` is asked again, so a request or reply lost (a flood filling the
        socket's buffer) costs a repeat, not the vehicle. One that does not answer within
        ``reply_timeout_s`` of wall time (simulation time stands still meanwhile), or is
        reported lost while we wait, is dropped.
        """
        self.seq += 1
        seq = self.seq
        requests = {n: wire.with_seq(r, seq) for n, r in requests.items() if n not in self.lost}
        for node in sorted(requests):
            self.chan.send(requests[node], self.addr[node])
        replies: dict[int, wire.Message] = {}
        now = time.monotonic()
        deadline, resend_at = now + self.cfg.reply_timeout_s, now + RESEND_S
        while missing := sorted(set(requests) - set(replies) - set(self.lost)):
            now = time.monotonic()
            if deadline - now <= 0:
                for node in missing:
                    self.note_lost(node, f"did not answer step {tick} within "
                                         f"{self.cfg.reply_timeout_s:g} s of wall time (hung)")
                break
            if now >= resend_at:
                for node in missing:
                    self.chan.send(requests[node], self.addr[node])
                self.resent += len(missing)
                resend_at = now + RESEND_S
            if not select.select([self.chan], [], [], min(deadline, resend_at) - now)[0]:
                continue
            for msg in self._recv_all():
                if msg.kind == wire.REPLY and msg.seq == seq and msg.node in requests:
                    replies[msg.node] = msg
                elif msg.kind != wire.REPLY:
                    self._take(msg)  # a REPLY to an earlier request, asked again: late
        return {n: m for n, m in replies.items() if n not in self.lost}

    def _recv_all(self) -> list[wire.Message]:
        """Every datagram waiting, from the run's processes about themselves (the rest
        counted, as :meth:`_recv`)."""
        out = []
        for msg, addr in self.chan.drain():
            sender = wire.LAUNCHER if addr == self.launcher_addr else self.node_of.get(addr)
            if sender != msg.node:
                self.chan.stats.foreign += 1
                continue
            out.append(msg)
        return out

    def _recv(self) -> wire.Message | None:
        """The next datagram from a vehicle of this run, about itself; None (counted) else."""
        got = self.chan.receive()
        if got is None:
            return None
        msg, addr = got
        sender = wire.LAUNCHER if addr == self.launcher_addr else self.node_of.get(addr)
        if sender != msg.node:
            self.chan.stats.foreign += 1  # right token, wrong port: not who it claims to be
            return None
        return msg

    def _note_states(self, replies: dict[int, wire.Message]) -> None:
        for node, msg in replies.items():
            if msg.state:
                self.states[node] = msg.state
        self.pos_m = self.states[:, :2].copy()

    def _strides(self, tick: int) -> list[tuple[float, bytes]]:
        """The physics requests that take every vehicle to tick ``tick``, each with the
        simulation time it ends at: one STEP without radio delay (and at tick 0, which holds
        the initial state), else a SUB per model substep, so that each copy in the air is
        delivered at its own time between them."""
        now_s, dt = tick * self.cfg.dt_s, self.cfg.dt_s
        if tick == 0 or not self.medium.radio.delayed:
            return [(now_s, wire.step_msg(tick, now_s))]
        n = int(self.scenario.model.substeps)
        ends = [now_s if j == n else (tick - 1) * dt + j * dt / n for j in range(1, n + 1)]
        return [(b, wire.sub_msg(tick, b, j == 0)) for j, b in enumerate(ends)]

    def _send(self, replies: dict[int, wire.Message], now_s: float,
              air: Schedule[Copy]) -> None:
        """Put what each replying node transmits at simulation ``now_s`` in the air."""
        for sender in sorted(replies):
            packets = [p for _, p in replies[sender].packets]
            reach = self.medium.in_range(sender, self.pos_m)
            for node, delay, packet in self.medium.transmit(sender, packets, reach, now_s):
                air.put(now_s + delay, (node, sender, packet))

    def _deliver_until(self, until_s: float, tick: int, air: Schedule[Copy]) -> None:
        """Deliver, in time order, every copy due by ``until_s``: each receiver hears it at
        its due time, and what it sends then goes into the air from that instant (without
        delay it is due at once: the next round, at the same instant)."""
        rounds, last_s = 0, -math.inf
        while (due := air.pop_instant(until_s)) is not None:
            due_s, copies = due
            rounds = rounds + 1 if due_s <= last_s + SAME_INSTANT_S else 1
            last_s = due_s
            if rounds > MAX_ROUNDS:
                raise RadioError(f"air traffic did not settle within {MAX_ROUNDS} rounds "
                                 f"at step {tick}")
            inbox: dict[int, list[tuple[int, bytes]]] = {}
            for node, sender, packet in copies:
                inbox.setdefault(node, []).append((sender, packet))
            replies = self._rpc({n: wire.round_msg(tick, due_s, False, pk)
                                 for n, pk in inbox.items()}, tick)
            self._send(replies, due_s, air)

    def run_lockstep(self) -> int:
        """Fly the whole run as the lockstep clock; returns the number of steps flown.

        Tick j runs at firmware time ``t_j = j * dt``; the flight's step k is
        ``j - warmup_ticks``. Per tick: each physics stride (:meth:`_strides`) starts once
        the copies due by its start are delivered, and what the vehicles send at its end
        goes into the air. At ``t_j`` the flight is judged first (so a flight's last
        instant sends nothing), then what the vehicles sent at ``t_j`` goes into the air,
        what is due by ``t_j`` is delivered, the leader decides, and its downlink goes the
        same way. Without radio delay everything is due the instant it is sent, so the
        traffic of ``t_j`` goes round at ``t_j`` until nothing is in flight. Everything
        waits for every answer, so the flight depends only on the seed.
        """
        dt, warmup = self.cfg.dt_s, self.cfg.warmup_ticks
        air: Schedule[Copy] = Schedule()
        for tick in range(warmup + self.cfg.max_ticks + 1):
            now_s, k = tick * dt, tick - warmup
            self.now_s = now_s
            if k == 0:
                self.flight_start_wall = time.monotonic()
            if self.leader_grace_over():
                break
            replies: dict[int, wire.Message] = {}  # nothing sent before the first stride
            sent_s = now_s
            for end_s, request in self._strides(tick):
                self._send(replies, sent_s, air)
                self._deliver_until(end_s, tick, air)
                replies = self._rpc({n: request for n in range(NUM_UAVS)}, tick)
                self._note_states(replies)
                sent_s = end_s
            if k > 0 and self.judge.observe(self.states, self._alive_mask()) != Outcome.RUNNING:
                break
            if k == self.cfg.max_ticks:
                self.judge.time_out()
                break
            self._send(replies, now_s, air)
            self._deliver_until(now_s, tick, air)
            if k >= 0 and leader_gone(self.lost) is None:
                replies = self._rpc({0: wire.round_msg(tick, now_s, True, [])}, tick)
                self._send(replies, now_s, air)
                self._deliver_until(now_s, tick, air)
        return self.judge.steps

    def _alive_mask(self, stale: Iterable[int] = ()) -> np.ndarray | None:
        """For the judge: None while every vehicle flies and reports, else False for the
        lost ones and for those whose latest state is ``stale``."""
        out = (self.lost.keys() & set(range(NUM_UAVS))) | set(stale)
        if not out:
            return None
        return np.array([n not in out for n in range(NUM_UAVS)])

    # ---------------------------------------------------------------- realtime
    def run_realtime(self, epoch_s: float) -> int:
        """Forward packets as they come and judge at each decision instant."""
        clock = RealtimeClock(epoch_s, self.cfg.speedup)
        dt, warmup_s = self.cfg.dt_s, self.cfg.warmup_s
        self.flight_start_wall = epoch_s + warmup_s / self.cfg.speedup
        late: Schedule[tuple[int, bytes]] = Schedule()
        """(receiver, datagram) due on wall time (``time.monotonic()``)"""
        tick = 1
        heard = [Watchdog() for _ in range(NUM_UAVS)]
        while True:
            self.now_s = max(0.0, clock.now_s())
            wake = clock.wall_until(warmup_s + tick * dt)
            if late:
                wake = min(wake, max(0.0, late.next_due_s() - time.monotonic()))
            ready, _, _ = select.select([self.chan, *self.air_sources], [], [], wake)  # type: ignore[type-var]
            for node, datagram in late.pop_until(time.monotonic()):
                self._send_air(node, datagram)
            for src in ready:
                if src is not self.chan:
                    self._air_in(src, clock.now_s(), late)
            # everything waiting at once: junk is dropped at O(1) each, and a flood of it
            # never keeps the flight from being judged below
            for msg in self._recv_all() if self.chan in ready else []:
                if msg.kind in (wire.AIR, wire.TRUTH) and msg.node in self.lost:
                    continue  # a lost vehicle is out of the run, even if it comes back
                if msg.kind == wire.AIR:
                    self._forward(msg, clock.now_s(), late)
                elif msg.kind == wire.TRUTH:
                    self.states[msg.node] = msg.state
                    self.pos_m[msg.node] = msg.state[:2]
                    heard[msg.node].feed(clock.now_s(), time.monotonic())
                else:
                    self._take(msg)
            if clock.now_s() >= warmup_s + tick * dt:
                self.now_s = clock.now_s()
                for node in self.alive:
                    quiet = heard[node].silent_s(self.now_s, time.monotonic())
                    if quiet is not None:
                        self.note_lost(node, f"silent for {quiet:.1f} s of simulation time "
                                             "(hung)")
                if self.leader_grace_over():
                    break
                # A vehicle silent for a step (hung, not yet declared) is not judged on its
                # frozen position: the others flying away from it is no comm failure.
                stale = [n for n in self.alive if heard[n].quiet_s(self.now_s) > dt]
                if self.judge.observe(self.states, self._alive_mask(stale)) != Outcome.RUNNING:
                    break
                if tick >= self.cfg.max_ticks:
                    self.judge.time_out()
                    break
                tick += 1
        return self.judge.steps

    def _forward(self, msg: wire.Message, now_s: float,
                 late: Schedule[tuple[int, bytes]]) -> None:
        """Realtime: deliver one node's packets sent at simulation ``now_s``, one datagram
        per receiver (those delayed go ``late``)."""
        inbox: dict[tuple[int, float], list[bytes]] = {}
        reach = self.medium.in_range(msg.node, self.pos_m)
        for node, delay, packet in self.medium.transmit(msg.node, [p for _, p in msg.packets],
                                                        reach, now_s):
            inbox.setdefault((node, delay), []).append(packet)
        for (node, delay), packets in inbox.items():
            if node in self.lost:
                continue
            out = wire.air_msg(msg.node, packets)
            if delay > 0:
                late.put(time.monotonic() + delay / self.cfg.speedup, (node, out))
            else:
                self._send_air(node, out)

    @property
    def air_sources(self) -> list[object]:
        """Realtime: sockets besides the side channel that packets arrive on (none here; a
        companion run's radio serves the followers' radios itself)."""
        return []

    def _air_in(self, src: object, now_s: float, late: Schedule[tuple[int, bytes]]) -> None:
        """Realtime: a datagram on one of :attr:`air_sources` (none here)."""
        raise RadioError(f"no air source {src!r} in this radio")

    def _send_air(self, node: int, datagram: bytes) -> None:
        """Realtime: hand vehicle ``node`` an AIR message (over the side channel here)."""
        self.chan.send(datagram, self.addr[node])

    # ---------------------------------------------------------------- end of run
    def finish(self) -> None:
        """Ask every live vehicle for its counters (they exit after answering)."""
        alive = self.alive
        for node in alive:
            self.chan.send(wire.finish_msg(), self.addr[node])
        deadline = time.monotonic() + FINISH_WAIT_S
        while not set(alive) <= self.counters.keys() and time.monotonic() < deadline:
            ready, _, _ = select.select([self.chan], [], [], deadline - time.monotonic())
            if ready:
                msg = self._recv()
                if msg is not None and msg.kind == wire.COUNTERS:
                    self.counters[msg.node] = msg.counters or {}

    def write_outputs(self, wall_time_s: float) -> FlightSummary:
        """Write the summary and tracks; return the summary."""
        radio: RadioStats = {**self.medium.stats(), "bad_datagrams": self.chan.stats.total,
                             "foreign_datagrams": self.chan.stats.foreign,
                             "requests_resent": self.resent,
                             "latency_s": self.medium.radio.latency_s,
                             "jitter_s": self.medium.radio.jitter_s,
                             "loss_model": self.medium.radio.loss_model,
                             "loss_prob": self.medium.loss_prob}
        summary = self.judge.summary(self.cfg.dt_s, wall_time_s, radio, self.counters)
        summary["clock"] = self.cfg.clock
        summary["speedup"] = self.cfg.speedup if self.cfg.clock == "realtime" else None
        summary["seed"] = self.cfg.seed
        summary["vehicles_reporting"] = len(self.counters)
        summary["flight_outcome"] = summary["outcome"]
        summary["outcome"], summary["reason"] = run_end(
            summary["outcome"], self.lost, self.interrupted, self.failure, self.now_s)
        summary["lost_vehicles"] = sorted(p.subject + 1 for p in self.lost.values()
                                          if p.subject < NUM_UAVS)
        summary["end_t_s"] = round(self.now_s, 3)
        summary["lost"] = [p.to_json() for p in sorted(self.lost.values(), key=lambda p: p.t_s)]
        try:
            write_summary(self.cfg.summary_path, summary)
            write_tracks(f"{self.cfg.log_dir}/tracks.npy", self.judge.tracks)
        except OSError as exc:
            # a full disk: the launcher's caller gets the summary and tells the user
            print(f"radio: could not write the summary or tracks: {exc}", file=sys.stderr)
            Path(self.cfg.summary_path).unlink(missing_ok=True)  # no half a summary
            text = json.dumps(summary, sort_keys=True)
            if len(text) <= wire.MAX_DATAGRAM - 1:
                self.chan.send(wire.summary_msg(text), self.launcher_addr)
        return summary


def main(argv: Iterable[str] | None = None, kind: type[Radio] = Radio) -> int:
    """Entry point: ``python -m swarm_sitl.processes.radio --config run.json``; ``kind``:
    the radio class (a companion run's, ``swarm_sitl.processes.air_radio``)."""
    parser = argparse.ArgumentParser(description="SITL radio medium and lockstep clock")
    parser.add_argument("--config", required=True)
    args = parser.parse_args(list(argv) if argv is not None else None)
    cfg = RunConfig.read(args.config)
    guard_stderr()
    try:
        radio = kind(cfg)
    except OSError as exc:
        if exc.errno != errno.EADDRINUSE:
            raise
        print(f"radio: its port was taken before it could bind: {exc}", file=sys.stderr)
        return PORT_TAKEN_EXIT
    # Everything built so far (pymavlink's tables, numpy) lives for the whole run: keep it
    # out of the cyclic collector's scans, which otherwise stall the realtime loop.
    gc.freeze()
    signal.signal(signal.SIGTERM, _interrupt)
    launcher = os.getppid()
    try:
        radio.wait_ready()
        if cfg.clock == "lockstep":
            radio.run_lockstep()
        else:
            radio.run_realtime(radio.start_realtime())
    except Interrupted as exc:
        radio.interrupted = exc.signame
        if os.getppid() != launcher:
            # the kernel's SIGTERM (PR_SET_PDEATHSIG): the launcher itself was killed
            radio.interrupted = f"the death of swarm sitl (pid {launcher})"
    except RadioError as exc:
        print(f"radio: {exc}", file=sys.stderr)
        radio.failure = str(exc)
    finally:
        # The ending's own writes must not be cut short by another SIGTERM.
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    wall = time.monotonic() - radio.flight_start_wall
    radio.finish()
    summary = radio.write_outputs(wall)
    if os.getppid() != launcher:
        # nobody is left to merge the vehicles' tlogs (they have flushed and gone by now,
        # after the counters' wait): do it here, keeping the parts
        merge_tlogs([Path(cfg.log_dir) / f"vehicle{n + 1}.tlog" for n in range(NUM_UAVS)],
                    Path(cfg.log_dir) / "run.tlog")
    print(f"radio: {summary['outcome']} after {summary['steps']} steps"
          + (f": {summary['reason']}" if summary.get("reason") else ""), file=sys.stderr)
    return 1 if radio.failure is not None else 0


if __name__ == "__main__":
    sys.exit(main())
