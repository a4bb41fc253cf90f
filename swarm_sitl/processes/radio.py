"""The radio medium process: range-limited, lossy air link between the six vehicles.

Every air packet a vehicle transmits comes here (one transmission). It is delivered to
each other UAV closer than ``d_com`` to the sender *at that moment*, by true positions the
vehicles report over the simulator's side channel, minus configured random loss. A unicast
packet whose next hop is out of range or lost counts as dropped. The radio also judges the
flight (``swarm_sitl.processes.summary``) and writes the summary and the tracks.

Clocks (``swarm_sitl.processes.clock``):

* ``lockstep``: the radio is the clock. Per decision step k it sends every vehicle ``STEP``
  (physics to t_k, then telemetry and uplink), then delivers air traffic in rounds at the
  same simulation time until no packet is in flight, then asks the leader's vehicle to
  consult the leader process (``decide``) and delivers the downlink the same way. Nothing
  advances until every addressed process has answered, so the flight depends only on the
  seed. Without radio delay messages take no simulation time. With delay (``comm.latency_s``,
  ``comm.jitter_s``) the radio runs the vehicles substep by substep and delivers each copy
  at its own simulation time in between (:meth:`Radio.run_lockstep_delayed`), the timing
  the env models (``swarm_sitl.model.radio_model``).
* ``realtime``: packets are forwarded as they arrive, each transmission after its delay of
  wall time scaled by the speed-up, and the flight is judged at each decision instant from
  the latest reported positions.

Loss, delay and duplication are ``swarm_sitl.model.radio_model``'s, on the radio's own seeded
stream; the Gilbert-Elliott link states run on simulation time.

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
import gc
import heapq
import math
import select
import signal
import sys
import time
from collections.abc import Callable, Iterable
from types import FrameType

import numpy as np

from follower_firmware.messages import unpack_air
from follower_firmware.params import FirmwareParams
from follower_firmware.swarm import NUM_UAVS
from swarm_sitl.model import radio_model
from swarm_sitl.model.outcome import Outcome
from swarm_sitl.model.radio_model import RadioParams
from swarm_sitl.processes import wire
from swarm_sitl.processes.clock import RealtimeClock
from swarm_sitl.processes.faults import (
    LostProcess,
    Watchdog,
    leader_gone,
    process_name,
    run_end,
)
from swarm_sitl.processes.run_config import HOST, RunConfig
from swarm_sitl.processes.summary import (
    FlightJudge,
    FlightSummary,
    MediumStats,
    RadioStats,
    write_summary,
    write_tracks,
)

MAX_ROUNDS = 32
"""air-traffic rounds per step before the radio declares a relay loop"""
FINISH_WAIT_S = 2.0
READY_TIMEOUT_S = 60.0
"""wall seconds the vehicles (and through vehicle 1, the leader process) may take to start"""
START_DELAY_S = 0.1


class RadioError(RuntimeError):
    """The run cannot continue (every vehicle lost, traffic never settles)."""


class Interrupted(Exception):
    """SIGTERM arrived: stop the run where it is, then write everything."""

    def __init__(self, signame: str) -> None:
        super().__init__(signame)
        self.signame = signame


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise Interrupted(signal.Signals(signum).name)


class Medium:
    """Who hears a transmission, and when: range at the sender's instant, then the radio
    model (``swarm_sitl.model.radio_model``: loss per link, one delay per transmission, duplicates).
    """

    def __init__(self, d_com_m: float, radio: RadioParams, seed: int) -> None:
        self.d_com_m = d_com_m
        self.radio = radio
        self.loss_prob = radio_model.mean_loss_prob(radio)
        # A stream of its own, so loss never shifts the vehicles' noise draws.
        self.rng = np.random.default_rng([seed, 0x5AD10])
        self.links = radio_model.LinkStates(radio, (NUM_UAVS, NUM_UAVS))
        self.transmissions = 0
        self.deliveries = 0
        self.losses = 0
        self.duplicates = 0
        self.packets_dropped = 0
        self.bad_packets = 0

    def in_range(self, sender: int, pos_m: np.ndarray) -> list[int]:
        """Nodes closer than d_com to ``sender`` (positions ``(6, 2)``), in index order."""
        # Plain floats: for six nodes this is several times faster than numpy, and every
        # microsecond here is on the realtime transit path.
        sx, sy = float(pos_m[sender, 0]), float(pos_m[sender, 1])
        return [n for n in range(NUM_UAVS) if n != sender
                and math.hypot(float(pos_m[n, 0]) - sx, float(pos_m[n, 1]) - sy) < self.d_com_m]

    def receivers(self, sender: int, packet: bytes, reach: list[int]) -> list[int]:
        """Nodes that hear ``packet`` sent by ``sender``: those in ``reach``, minus losses
        (each once; delays and duplicates are :meth:`transmit`'s)."""
        return sorted({n for n, _, _ in self.transmit(sender, [packet], reach, 0.0)})

    def transmit(self, sender: int, packets: list[bytes], reach: list[int],
                 now_s: float) -> list[tuple[int, float, bytes]]:
        """(receiver, delay_s, packet) of every copy that arrives of what ``sender`` sends
        at simulation ``now_s``: each packet is one transmission, heard by ``reach`` minus
        the lost. The burst takes one delay (a radio sends it in order, and MAVLink signing
        drops a frame older than one already heard from its stream); a duplicate arrives
        one more delay later."""
        if not packets:
            return []
        delay = float(radio_model.delays_s(self.rng, (1,), self.radio)[0])
        out: list[tuple[int, float, bytes]] = []
        for packet in packets:
            heard = self._hear(sender, packet, reach, now_s)
            twice = radio_model.duplicated(self.rng, (len(heard),), self.radio)
            again = radio_model.delays_s(self.rng, (int(twice.sum()),), self.radio)
            self.duplicates += int(twice.sum())
            out += [(n, delay, packet) for n in heard]
            out += [(n, delay + float(d), packet)
                    for n, d in zip([n for n, t in zip(heard, twice, strict=True) if t], again,
                                    strict=True)]
        return out

    def _hear(self, sender: int, packet: bytes, reach: list[int], now_s: float) -> list[int]:
        """One transmission: who of ``reach`` hears it (the counters follow)."""
        self.transmissions += 1
        try:
            next_hop = unpack_air(packet).next_hop
        except ValueError:
            self.bad_packets += 1
            next_hop = None
        out = reach
        if self.radio.lossy and reach:
            idx = np.array(reach)
            bad = self.links.at(self.rng, (np.full(idx.size, sender), idx), now_s)
            lost = radio_model.lost(self.rng, bad, (idx.size,), self.radio)
            out = [n for n, gone in zip(reach, lost, strict=True) if not gone]
            self.losses += len(reach) - len(out)
        self.deliveries += len(out)
        if next_hop is not None and next_hop not in out:
            self.packets_dropped += 1
        return out

    def stats(self) -> MediumStats:
        """Counters for the summary."""
        return {"transmissions": self.transmissions, "deliveries": self.deliveries,
                "losses": self.losses, "duplicates": self.duplicates,
                "packets_dropped": self.packets_dropped, "bad_packets": self.bad_packets}


class Radio:
    """The radio process: one UDP socket to every vehicle on HOST."""

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.scenario = cfg.load_scenario()
        setup = cfg.load_episode().setup
        self.pos_m = setup.state[0, :, :2].astype(float).copy()
        self.states = setup.state[0].astype(float).copy()
        self.judge = FlightJudge(self.scenario, setup)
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
        self.clock_now_s: Callable[[], float] = lambda: 0.0
        """realtime: simulation time now (the Gilbert-Elliott links run on it)"""
        self._seq = 0

    def wait_ready(self) -> None:
        """Wait for a HELLO from every vehicle (they repeat it until answered)."""
        ready: set[int] = set()
        deadline = time.monotonic() + READY_TIMEOUT_S
        while not set(self.alive) <= ready:
            left = deadline - time.monotonic()
            if left <= 0:
                missing = sorted(set(self.alive) - ready)
                raise RadioError(f"vehicle(s) {missing} never came up within "
                                 f"{READY_TIMEOUT_S:.0f} s")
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

        One that does not answer within ``reply_timeout_s`` of wall time (simulation time
        stands still meanwhile), or is reported lost while we wait, is dropped.
        """
        requests = {n: r for n, r in requests.items() if n not in self.lost}
        for node in sorted(requests):
            self.chan.send(requests[node], self.addr[node])
        replies: dict[int, wire.Message] = {}
        deadline = time.monotonic() + self.cfg.reply_timeout_s
        while missing := sorted(set(requests) - set(replies) - set(self.lost)):
            left = deadline - time.monotonic()
            if left <= 0:
                for node in missing:
                    self.note_lost(node, f"did not answer step {tick} within "
                                         f"{self.cfg.reply_timeout_s:g} s of wall time (hung)")
                break
            ready, _, _ = select.select([self.chan], [], [], left)
            if not ready:
                continue
            msg = self._recv()
            if msg is None:
                continue
            if msg.kind == wire.REPLY and msg.tick == tick and msg.node in requests:
                replies[msg.node] = msg
            else:
                self._take(msg)
        return {n: m for n, m in replies.items() if n not in self.lost}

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

    def _exchange(self, pending: list[tuple[int, bytes]], tick: int, now_s: float) -> None:
        """Deliver air traffic in rounds until nothing is in flight."""
        rounds = 0
        while pending:
            rounds += 1
            if rounds > MAX_ROUNDS:
                raise RadioError(f"air traffic did not settle within {MAX_ROUNDS} rounds "
                                 f"at step {tick}")
            inbox: dict[int, list[tuple[int, bytes]]] = {}
            for sender, packet in pending:
                reach = self.medium.in_range(sender, self.pos_m)
                for node, _, _ in self.medium.transmit(sender, [packet], reach, now_s):
                    inbox.setdefault(node, []).append((sender, packet))
            requests = {n: wire.round_msg(tick, now_s, False, pk) for n, pk in inbox.items()}
            replies = self._rpc(requests, tick)
            pending = [(n, p) for n in sorted(replies) for _, p in replies[n].packets]

    def run_lockstep(self) -> int:
        """Fly the whole run as the lockstep clock; returns the number of steps flown.

        Tick j runs at firmware time ``j * dt``; the flight's step k is ``j - warmup_ticks``.
        """
        if self.medium.radio.delayed:
            return self.run_lockstep_delayed()
        dt, warmup = self.cfg.dt_s, self.cfg.warmup_ticks
        for tick in range(warmup + self.cfg.max_ticks + 1):
            now_s, k = tick * dt, tick - warmup
            self.now_s = now_s
            if k == 0:
                self.flight_start_wall = time.monotonic()
            if self.leader_grace_over():
                break
            replies = self._rpc({n: wire.step_msg(tick, now_s) for n in range(NUM_UAVS)}, tick)
            self._note_states(replies)
            if k > 0 and self.judge.observe(self.states, self._alive_mask()) != Outcome.RUNNING:
                break
            if k == self.cfg.max_ticks:
                self.judge.time_out()
                break
            pending = [(n, p) for n in sorted(replies) for _, p in replies[n].packets]
            self._exchange(pending, tick, now_s)
            if k >= 0 and leader_gone(self.lost) is None:
                replies = self._rpc({0: wire.round_msg(tick, now_s, True, [])}, tick)
                self._exchange([(0, p) for _, p in replies[0].packets] if 0 in replies
                               else [], tick, now_s)
        return self.judge.steps

    def _alive_mask(self, stale: Iterable[int] = ()) -> np.ndarray | None:
        """For the judge: None while every vehicle flies and reports, else False for the
        lost ones and for those whose latest state is ``stale``."""
        out = (self.lost.keys() & set(range(NUM_UAVS))) | set(stale)
        if not out:
            return None
        return np.array([n not in out for n in range(NUM_UAVS)])

    # ------------------------------------------------------ lockstep with delay
    def _schedule(self, sender: int, packets: Iterable[bytes], now_s: float,
                  air: list[tuple[float, int, int, int, bytes]]) -> None:
        """Put one node's transmissions at simulation ``now_s`` in the air."""
        reach = self.medium.in_range(sender, self.pos_m)
        for node, delay, packet in self.medium.transmit(sender, list(packets), reach, now_s):
            heapq.heappush(air, (now_s + delay, self._seq, node, sender, packet))
            self._seq += 1

    def _schedule_replies(self, replies: dict[int, wire.Message], now_s: float,
                          air: list[tuple[float, int, int, int, bytes]]) -> None:
        for node in sorted(replies):
            self._schedule(node, (p for _, p in replies[node].packets), now_s, air)

    def _deliver_until(self, until_s: float, tick: int,
                       air: list[tuple[float, int, int, int, bytes]]) -> None:
        """Deliver, in time order, every copy due by ``until_s``; each receiver hears it at
        its own due time, and what it sends then goes into the air from that instant."""
        rounds = 0
        while air and air[0][0] <= until_s + 1e-9:
            rounds += 1
            if rounds > MAX_ROUNDS * NUM_UAVS * 4:
                raise RadioError(f"air traffic did not settle at step {tick}")
            due = air[0][0]
            inbox: dict[int, list[tuple[int, bytes]]] = {}
            while air and air[0][0] <= due + 1e-9:
                _, _, node, sender, packet = heapq.heappop(air)
                inbox.setdefault(node, []).append((sender, packet))
            replies = self._rpc({n: wire.round_msg(tick, due, False, pk)
                                 for n, pk in inbox.items()}, tick)
            self._schedule_replies(replies, due, air)

    def run_lockstep_delayed(self) -> int:
        """Lockstep with radio delay (``swarm_sitl.model.radio_model``): physics in substeps, and
        each copy delivered at its own simulation time between them.

        Per substep boundary b: the copies due by b are delivered, then every vehicle
        advances one substep to b under the command latched at the previous boundary and
        does its periodic work at b (reporting ``report_lead_s`` before each decision); at a
        decision instant the flight is judged and the leader decides. Everything waits for
        every answer, so the flight still depends only on the seed.
        """
        dt, warmup = self.cfg.dt_s, self.cfg.warmup_ticks
        substeps = int(self.scenario.model.substeps)
        air: list[tuple[float, int, int, int, bytes]] = []
        self._seq = 0
        for tick in range(warmup + self.cfg.max_ticks + 1):
            now_s, k = tick * dt, tick - warmup
            self.now_s = now_s
            if k == 0:
                self.flight_start_wall = time.monotonic()
            if self.leader_grace_over():
                break
            if tick == 0:
                replies = self._rpc({n: wire.step_msg(0, 0.0) for n in range(NUM_UAVS)}, 0)
                self._note_states(replies)
                self._schedule_replies(replies, 0.0, air)
            for j in range(1, substeps + 1 if tick > 0 else 0):
                b = now_s if j == substeps else (tick - 1) * dt + j * dt / substeps
                self._deliver_until(b, tick, air)
                replies = self._rpc({n: wire.sub_msg(tick, b, j == 1)
                                     for n in range(NUM_UAVS)}, tick)
                self._note_states(replies)
                self._schedule_replies(replies, b, air)
            self._deliver_until(now_s, tick, air)
            if k > 0 and self.judge.observe(self.states, self._alive_mask()) != Outcome.RUNNING:
                break
            if k == self.cfg.max_ticks:
                self.judge.time_out()
                break
            if k >= 0 and leader_gone(self.lost) is None:
                replies = self._rpc({0: wire.round_msg(tick, now_s, True, [])}, tick)
                self._schedule_replies(replies, now_s, air)
                self._deliver_until(now_s, tick, air)
        return self.judge.steps

    # ---------------------------------------------------------------- realtime
    def run_realtime(self, epoch_s: float) -> int:
        """Forward packets as they come and judge at each decision instant."""
        clock = RealtimeClock(epoch_s, self.cfg.speedup)
        self.clock_now_s = clock.now_s
        dt, warmup_s = self.cfg.dt_s, self.cfg.warmup_s
        self.flight_start_wall = epoch_s + warmup_s / self.cfg.speedup
        late: list[tuple[float, int, int, bytes]] = []
        seq = 0
        tick = 1
        heard = [Watchdog() for _ in range(NUM_UAVS)]
        while True:
            self.now_s = max(0.0, clock.now_s())
            wake = clock.wall_until(warmup_s + tick * dt)
            if late:
                wake = min(wake, max(0.0, late[0][0] - time.monotonic()))
            ready, _, _ = select.select([self.chan], [], [], wake)
            while late and late[0][0] <= time.monotonic():
                _, _, node, datagram = heapq.heappop(late)
                self.chan.send(datagram, self.addr[node])
            if ready:
                msg = self._recv()
                if msg is None:
                    continue
                if msg.kind in (wire.AIR, wire.TRUTH) and msg.node in self.lost:
                    continue  # a lost vehicle is out of the run, even if it comes back
                if msg.kind == wire.AIR:
                    seq = self._forward(msg, late, seq)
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

    def _forward(self, msg: wire.Message, late: list[tuple[float, int, int, bytes]],
                 seq: int) -> int:
        """Realtime: deliver one node's simultaneous packets, one datagram per receiver."""
        inbox: dict[tuple[int, float], list[bytes]] = {}
        reach = self.medium.in_range(msg.node, self.pos_m)
        now_s = self.clock_now_s()
        for node, delay, packet in self.medium.transmit(msg.node, [p for _, p in msg.packets],
                                                        reach, now_s):
            inbox.setdefault((node, delay), []).append(packet)
        for (node, delay), packets in inbox.items():
            if node in self.lost:
                continue
            out = wire.air_msg(msg.node, packets)
            if delay > 0:
                due = time.monotonic() + delay / self.cfg.speedup
                heapq.heappush(late, (due, seq, node, out))
                seq += 1
            else:
                self.chan.send(out, self.addr[node])
        return seq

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
        write_summary(self.cfg.summary_path, summary)
        write_tracks(f"{self.cfg.log_dir}/tracks.npy", self.judge.tracks)
        return summary


def main(argv: Iterable[str] | None = None) -> int:
    """Entry point: ``python -m swarm_sitl.processes.radio --config run.json``."""
    parser = argparse.ArgumentParser(description="SITL radio medium and lockstep clock")
    parser.add_argument("--config", required=True)
    args = parser.parse_args(list(argv) if argv is not None else None)
    cfg = RunConfig.read(args.config)
    radio = Radio(cfg)
    # Everything built so far (pymavlink's tables, numpy) lives for the whole run: keep it
    # out of the cyclic collector's scans, which otherwise stall the realtime loop.
    gc.freeze()
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        radio.wait_ready()
        if cfg.clock == "lockstep":
            radio.run_lockstep()
        else:
            radio.run_realtime(radio.start_realtime())
    except Interrupted as exc:
        radio.interrupted = exc.signame
    except RadioError as exc:
        print(f"radio: {exc}", file=sys.stderr)
        radio.failure = str(exc)
    finally:
        # The ending's own writes must not be cut short by another SIGTERM.
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    wall = time.monotonic() - radio.flight_start_wall
    radio.finish()
    summary = radio.write_outputs(wall)
    print(f"radio: {summary['outcome']} after {summary['steps']} steps"
          + (f": {summary['reason']}" if summary.get("reason") else ""), file=sys.stderr)
    return 1 if radio.failure is not None else 0


if __name__ == "__main__":
    sys.exit(main())
