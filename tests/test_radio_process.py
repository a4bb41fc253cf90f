"""The SITL radio process driven for real over loopback by stand-in vehicles: a lost
vehicle's reports (repeated by the launcher, as it does) must not stop the Gilbert-Elliott
links in realtime, nor reorder the copies due at one instant in delayed lockstep."""

from __future__ import annotations

import json
import math
import select
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from follower_firmware.messages import AirPacket, pack_air, unpack_air
from follower_firmware.swarm import NUM_UAVS
from swarm_sitl.model.config import load_scenario, scenario_to_dict
from swarm_sitl.model.scenario import episode_to_dict, sitl_episode
from swarm_sitl.processes import wire
from swarm_sitl.processes.launcher import free_udp_ports
from swarm_sitl.processes.radio import Radio
from swarm_sitl.processes.run_config import HOST, RunConfig, new_token

DEAD = NUM_UAVS - 1
"""the vehicle the launcher reports dead, over and over, while the others fly on"""
_SEQ = struct.Struct("<BI")


def run_config(tmp_path: Path, sets: list[str], clock: str, duration_s: float,
               speedup: float = 1.0) -> RunConfig:
    """A run's settings on fresh loopback ports, as the launcher writes them."""
    sc = load_scenario("keep", sets)
    ports = free_udp_ports(10)
    return RunConfig(
        scenario=scenario_to_dict(sc), episode=episode_to_dict(sitl_episode(sc, 1)), seed=1,
        clock=clock, speedup=speedup, duration_s=duration_s, radio_port=ports[0],
        vehicle_ports=tuple(ports[1:7]), companion_port=ports[7], leader_port=ports[8],
        launcher_port=ports[9], gcs_url="udpout:127.0.0.1:9", log_dir=str(tmp_path),
        summary_path=str(tmp_path / "summary.json"), token=new_token())


def air(sender: int, count: int) -> bytes:
    """A broadcast air packet that says who sent it and its place in the sender's order."""
    return pack_air(AirPacket(sender, None, 0, _SEQ.pack(sender, count)))


def sent_as(packet: bytes) -> tuple[int, int]:
    """(sender, place in its order) of a packet made by :func:`air`."""
    sender, count = _SEQ.unpack(unpack_air(packet).payload)
    return int(sender), int(count)


class Fleet:
    """Six stand-in vehicles and the launcher, each on its own socket, in one thread.

    ``serve(node, msg)`` answers each datagram the radio sends a vehicle; ``tick()`` runs
    between datagrams (the vehicles' own periodic sends). A vehicle says HELLO until the
    radio's first word, as the real ones do.
    """

    def __init__(self, cfg: RunConfig) -> None:
        self.cfg = cfg
        self.radio_addr = (HOST, cfg.radio_port)
        self.socks = [self._bind(p) for p in cfg.vehicle_ports]
        self.launcher = self._bind(cfg.launcher_port)
        self.token = cfg.token_bytes
        self.stop = threading.Event()
        self.thread: threading.Thread | None = None

    def _bind(self, port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((HOST, port))
        return s

    def send(self, node: int, payload: bytes) -> None:
        """One datagram from vehicle ``node`` to the radio, with the run's token."""
        self.socks[node].sendto(self.token + payload, self.radio_addr)

    def report_dead(self) -> None:
        """The launcher's LOST report for the dead vehicle (it repeats it every 0.5 s)."""
        self.launcher.sendto(self.token + wire.lost_msg(wire.LAUNCHER, DEAD, "killed by "
                                                        "signal 9"), self.radio_addr)

    def start(self, serve: Callable[[int, wire.Message], None],
              tick: Callable[[], None]) -> None:
        """Serve in a thread until :meth:`close`."""
        def loop() -> None:
            up: set[int] = set()
            hello_at = 0.0
            while not self.stop.is_set():
                if len(up) < NUM_UAVS and time.monotonic() >= hello_at:
                    hello_at = time.monotonic() + 0.1
                    for node in set(range(NUM_UAVS)) - up:
                        self.send(node, wire.hello_msg(node))
                for sock in select.select(self.socks, [], [], 0.002)[0]:
                    node = self.socks.index(sock)
                    up.add(node)
                    serve(node, wire.decode(sock.recv(70000)[len(self.token):]))
                tick()

        self.thread = threading.Thread(target=loop, daemon=True)
        self.thread.start()

    def close(self) -> None:
        """Stop serving and close every socket."""
        self.stop.set()
        if self.thread is not None:
            self.thread.join(5)
        for sock in [*self.socks, self.launcher]:
            sock.close()


BURSTY = ["comm.loss_model='gilbert_elliott'", "comm.ge_good_loss_prob=0.0",
          "comm.ge_bad_loss_prob=1.0", "comm.ge_good_mean_s=0.5", "comm.ge_bad_mean_s=0.5"]


def spells(heard: np.ndarray) -> tuple[int, int]:
    """(loss bursts of 3 packets or more, delivered stretches of 3 packets or more)."""
    pieces = np.split(heard, np.flatnonzero(np.diff(heard.astype(int))) + 1)
    return (sum(1 for p in pieces if not p[0] and p.size >= 3),
            sum(1 for p in pieces if p[0] and p.size >= 3))


def test_realtime_bursty_links_keep_changing_after_a_vehicle_is_lost(tmp_path: Path) -> None:
    # The radio process itself, on 16 s of simulation time at 4x; each link's good and bad
    # spells last 0.5 s on average, so a link goes bad and comes back a dozen times or more.
    cfg = run_config(tmp_path, BURSTY, "realtime", duration_s=16.0, speedup=4.0)
    cfg.write(tmp_path / "run.json")
    states = cfg.load_episode().setup.state[0].astype(float)
    sender = 0
    gap_m = np.hypot(*(states[:, :2] - states[sender, :2]).T)
    receiver = next(n for n in range(1, DEAD) if gap_m[n] < cfg.load_scenario().comm.d_com_m)
    fleet = Fleet(cfg)
    sent: list[float] = []
    heard: set[int] = set()
    flying = [math.inf, 0.0]  # wall times: the next send (from the flight's start), report

    def serve(node: int, msg: wire.Message) -> None:
        if msg.kind == wire.AIR and node == receiver and msg.node == sender:
            heard.update(sent_as(p)[1] for _, p in msg.packets)
        elif msg.kind == wire.START and node == sender:
            flying[0] = msg.now_s + cfg.warmup_s / cfg.speedup
        elif msg.kind == wire.FINISH:
            fleet.send(node, wire.counters_msg(node, {}))

    def tick() -> None:
        now = time.monotonic()
        if now < flying[0]:
            return
        flying[0] = now + 0.01
        for node in range(DEAD):
            fleet.send(node, wire.truth_msg(node, 0.0, states[node]))
        fleet.send(sender, wire.air_msg(sender, [air(sender, len(sent))]))
        sent.append(now)
        if now >= flying[1]:
            flying[1] = now + 0.5
            fleet.report_dead()

    fleet.start(serve, tick)
    try:
        proc = subprocess.run([sys.executable, "-m", "swarm_sitl.processes.radio", "--config",
                               str(tmp_path / "run.json")], capture_output=True, text=True,
                              timeout=120)
    finally:
        fleet.close()
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(Path(cfg.summary_path).read_text())
    assert summary["lost_vehicles"] == [DEAD + 1] and summary["outcome"] == "vehicle_lost"
    got = np.isin(np.arange(len(sent)), sorted(heard))
    bursts, stretches = spells(got)
    assert len(sent) > 100 and bursts >= 4 and stretches >= 4, (len(sent), bursts, stretches)


def test_delayed_lockstep_delivers_copies_due_together_in_send_order(tmp_path: Path) -> None:
    # No jitter: every copy takes exactly one latency, so what a vehicle sends at one
    # instant (relaying what it heard, then its substep's own packet) is due together.
    cfg = run_config(tmp_path, ["comm.latency_s=0.1"], "lockstep", duration_s=3.0)
    radio = Radio(cfg)
    states = cfg.load_episode().setup.state[0].astype(float)
    fleet = Fleet(cfg)
    counts = [0] * NUM_UAVS
    rounds: list[list[tuple[int, int]]] = []

    def transmit(node: int) -> list[bytes]:
        counts[node] += 1
        return [air(node, counts[node])]

    def serve(node: int, msg: wire.Message) -> None:
        if msg.kind in (wire.STEP, wire.SUB):
            if node == 0:
                fleet.report_dead()  # arrives while the radio waits for the substep
            fleet.send(node, wire.reply_msg(msg.tick, node, states[node], transmit(node),
                                             msg.seq))
        elif msg.kind == wire.ROUND:
            rounds.append([sent_as(p) for _, p in msg.packets])
            out = transmit(node) if msg.packets else []
            fleet.send(node, wire.reply_msg(msg.tick, node, states[node], out, msg.seq))

    fleet.start(serve, lambda: None)
    try:
        radio.wait_ready()
        radio.run_lockstep()
    finally:
        fleet.close()
        radio.chan.close()
    assert DEAD in radio.lost and radio.judge.steps == 6
    # per round, each sender's packets in the order it sent them
    orders = [[c for s, c in heard if s == sender] for heard in rounds
              for sender in {s for s, _ in heard}]
    assert sum(len(o) > 1 for o in orders) > 20  # the case in question does occur
    wrong = [o for o in orders if o != sorted(o)]
    assert not wrong, f"{len(wrong)} of {len(orders)} deliveries out of send order: {wrong[:3]}"


@pytest.mark.parametrize("sets", [[], ["comm.latency_s=0.1"]], ids=["no-delay", "delay"])
def test_lockstep_flies_on_without_a_vehicle_reported_dead(tmp_path: Path,
                                                          sets: list[str]) -> None:
    cfg = run_config(tmp_path, sets, "lockstep", duration_s=2.0)
    radio = Radio(cfg)
    states = cfg.load_episode().setup.state[0].astype(float)
    fleet = Fleet(cfg)
    asked_later: set[int] = set()

    def serve(node: int, msg: wire.Message) -> None:
        if msg.tick > 1:
            asked_later.add(node)
        if node == 0 and msg.kind in (wire.STEP, wire.SUB) and msg.tick == 1:
            fleet.report_dead()
        if msg.kind in (wire.STEP, wire.SUB, wire.ROUND):
            fleet.send(node, wire.reply_msg(msg.tick, node, states[node], [], msg.seq))

    fleet.start(serve, lambda: None)
    try:
        radio.wait_ready()
        steps = radio.run_lockstep()
    finally:
        fleet.close()
        radio.chan.close()
    assert steps == 4 and DEAD in radio.lost and asked_later == set(range(DEAD))
