"""The leader process: the swarm's only brain, on the leader UAV's companion link.

It hears follower states as ODOMETRY frames that the leader's vehicle relays from the
uplink, keeps each follower's last delivered state and its age, builds the env's
observation with :func:`leader_brain.runtime.observation.build_observation` (unchanged), runs the
numpy policy (or a scripted controller), and sends one SET_ATTITUDE_TARGET per UAV through
the leader's vehicle into the downlink. A follower that is no longer heard keeps getting
setpoints from its last known state (as the env does); a follower never heard gets them
from its starting state in the flight plan if the leader was given one (the env's leader
view at reset), else none.
The state keeping and the decision are :class:`leader_brain.runtime.brain.LeaderBrain`'s;
this module is the process around it (link, clocks, hello, counters). With a
decentralized policy the brain is :class:`leader_brain.runtime.dec_leader.DecLeaderBrain`:
the leader's own actor, and the leader's table of the swarm to each follower instead of its
setpoint (each follower's actor runs in its own vehicle).
A follower silent for :data:`FOLLOWER_LOST_S` is reported lost (a line in the leader's log,
``lost_followers`` in its counters), and found again when it is heard again.

Deployable runtime: this module imports neither torch nor ``swarm_sitl`` (a test checks
``sys.modules``). Clocks: in lockstep it decides when the vehicle's SYSTEM_TIME marker
arrives and echoes the marker after its setpoints; in realtime it decides every decision
step of wall time divided by the speed-up.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import sys
import time
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from follower_firmware.dec_actor import is_dec_policy, load_dec_policy
from follower_firmware.dec_pilot import write_times
from follower_firmware.keys import persist_replay, signing_for
from follower_firmware.link import (
    COMPANION_LINK,
    Link,
    LinkTimeout,
    MavCodec,
    UdpLink,
    is_signed,
    mavlink,
    open_link,
)
from follower_firmware.messages import LEADER_COMPID, VEHICLE_COMPID, state_from_message
from follower_firmware.process import process_main
from follower_firmware.swarm import NUM_UAVS
from leader_brain.runtime.brain import Act, Decision, LeaderBrain
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.dec_leader import DecLeaderBrain, TimedPolicy
from leader_brain.runtime.heal import Healer
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.pilot import make_policy_pilot
from leader_brain.runtime.policy import PolicyFileError, check_limits
from leader_brain.runtime.policy_check import load_checked_policy

HELLO_PERIOD_S = 0.2
FOLLOWER_LOST_S = 2.0
"""simulation seconds without a state from a follower heard before: reported lost (four
decision steps: one late uplink round is not a loss)"""
ROLE = "leader"
"""this process's name for its saved signing state"""


@dataclass(frozen=True)
class LeaderConfig:
    """What the leader process is told at start (written as JSON by ``swarm sitl``)."""

    mission: dict[str, Any]
    """the mission as plain JSON values (``Mission.to_json``)"""
    target: tuple[float, float, float]
    obstacle: tuple[float, float, float]
    ref_heading_rad: float
    companion_url: str
    clock: str = "lockstep"
    speedup: float = 1.0
    policy: str | None = None
    controller: str | None = None
    reply_timeout_s: float = 60.0
    transit_log: str | None = None
    key_file: str | None = None
    """the swarm's signing key file; None talks unsigned"""
    companion_bind_port: int = 0
    """local UDP port of a udpout companion link (the vehicle accepts only this one)"""
    counters_path: str | None = None
    """where to write :meth:`LeaderProcess.counters` at exit"""
    times_path: str | None = None
    """where to write each decision's CPU times at exit (:meth:`LeaderProcess.times`)"""
    planned: tuple[tuple[float, ...], ...] | None = None
    """the followers' starting states ``(5, 6)`` in the flight plan (the mission plan a real
    leader takes off with): its view of a follower until it hears it; None: none known"""

    def __post_init__(self) -> None:
        if (self.policy is None) == (self.controller is None):
            raise ValueError("give exactly one of policy and controller")
        if self.clock not in ("lockstep", "realtime"):
            raise ValueError(f"clock must be lockstep or realtime, got {self.clock!r}")

    def write(self, path: Path) -> None:
        """Write as JSON."""
        Path(path).write_text(json.dumps(dataclasses.asdict(self), indent=2))

    @classmethod
    def read(cls, path: str | Path) -> LeaderConfig:
        """Read a file written by :meth:`write`."""
        data = json.loads(Path(path).read_text())
        data["target"] = tuple(data["target"])
        data["obstacle"] = tuple(data["obstacle"])
        if data.get("planned") is not None:
            data["planned"] = tuple(tuple(row) for row in data["planned"])
        return cls(**data)


def make_act(cfg: LeaderConfig, mission: Mission,
             timed: list[TimedPolicy] | None = None) -> Act:
    """The decision function: view -> physical actions ``(N, 6, 2)``; a policy's forward
    passes are timed by the :class:`TimedPolicy` appended to ``timed``."""
    if cfg.controller is not None:
        name = cfg.controller
        return Healer(lambda m: make_controller(name, m), mission)
    assert cfg.policy is not None  # __post_init__: exactly one of policy and controller
    policy = TimedPolicy(load_checked_policy(cfg.policy, mission, mission.task))
    if timed is not None:
        timed.append(policy)
    # the formation heals around a follower it no longer hears (leader_brain.runtime.heal)
    return Healer(lambda m: make_policy_pilot(policy, m), mission)


def make_brain(cfg: LeaderConfig, mission: Mission,
               timed: list[TimedPolicy]) -> LeaderBrain:
    """The leader's brain: a dec policy's leader actor (``dec_leader``), else a central
    decision on the view (:func:`make_act`)."""
    if cfg.policy is not None and is_dec_policy(cfg.policy):
        policy = load_dec_policy(cfg.policy)
        check_limits(policy.meta, mission.limits)
        return DecLeaderBrain(mission, cfg.target, cfg.obstacle, cfg.ref_heading_rad, policy)
    return LeaderBrain(mission, cfg.target, cfg.obstacle, cfg.ref_heading_rad,
                       make_act(cfg, mission, timed),
                       None if cfg.planned is None else np.asarray(cfg.planned))


class LeaderProcess:
    """The brain on a MAVLink link to the leader's vehicle.

    ``sink``, when given, receives each decision instead of the link (``swarm fly
    --dry-run``); ``stop_after`` ends the run loops after that many decisions.
    """

    def __init__(self, cfg: LeaderConfig, link: Link,
                 sink: Callable[[float, Decision], None] | None = None,
                 stop_after: int | None = None) -> None:
        self.cfg = cfg
        mission = Mission.from_json(json.dumps(cfg.mission))
        self.timed: list[TimedPolicy] = []
        self.brain = make_brain(cfg, mission, self.timed)
        self.decide_s: list[tuple[int, float]] = []
        """each decision's time (ms) and this thread's CPU seconds for it (observation,
        forward pass, setpoints)"""
        self.link = link
        self.sink = sink
        self.stop_after = stop_after
        self.key_path = Path(cfg.key_file) if cfg.key_file is not None else None
        signing = (None if self.key_path is None
                   else signing_for(self.key_path, ROLE, COMPANION_LINK))
        # One codec signs what goes out and checks what comes in (parsing ignores its ids).
        self.codec = MavCodec(1, LEADER_COMPID, signing=signing)
        self.sent: list[tuple[int, int, int, int]] = []
        self.pending: list[mavlink.MAVLink_message] = []
        """messages that arrived with the vehicle's first answer"""
        self.extra_markers = 0
        self.link_errors = 0
        self.peer_changes = 0
        """times a listening link moved to a new peer (after a frame that vouched for it)"""
        self.lost_now: set[int] = set()
        """sysids of followers silent for FOLLOWER_LOST_S now"""
        self.lost_ever: set[int] = set()

    def heartbeat_frame(self) -> bytes:
        return self.codec.encode(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink.MAV_STATE_ACTIVE, 3))

    def recv_early(self, timeout_s: float) -> bytes | None:
        """A datagram, or None when none came in time or the vehicle's port is not open
        yet: what waiting for the vehicle to speak tolerates."""
        try:
            return self.link.recv(timeout_s)
        except LinkTimeout:
            return None
        except ConnectionRefusedError:
            # The vehicle's port is not open yet. Not counted in link_errors: how often
            # depends only on which process started first.
            time.sleep(HELLO_PERIOD_S)
            return None

    def hello(self) -> None:
        """Say hello until the vehicle speaks, then take in what it said."""
        deadline = time.monotonic() + self.cfg.reply_timeout_s
        while time.monotonic() < deadline:
            self.link.send(self.heartbeat_frame())
            data = self.recv_early(HELLO_PERIOD_S)
            if data is not None:
                self.pending = self.take(data)
                return
        raise LinkTimeout(f"the leader's vehicle never answered within "
                          f"{self.cfg.reply_timeout_s:.0f} s")

    def take(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """Parse one datagram from the vehicle, keep the states; return the other messages."""
        return self.take_messages(self.codec.parse(data))

    def take_messages(self, msgs: Iterable[mavlink.MAVLink_message]
                      ) -> list[mavlink.MAVLink_message]:
        """Keep the states among parsed messages (of the datagram just received); return the
        other messages."""
        rest = []
        vouched = False
        for msg in msgs:
            vouched = vouched or self._vouches(msg)
            if msg.get_type() == "ODOMETRY":
                try:
                    sysid, state, time_s = state_from_message(msg)
                except ValueError:
                    self.brain.rejected["non_finite"] += 1
                    continue
                self.brain.on_state(sysid, state, time_s)
            else:
                rest.append(msg)
        if vouched and isinstance(self.link, UdpLink):
            before = self.link.peer
            if self.link.adopt() and before is not None:
                # the vehicle came back from another address: worth a line, the first is not
                self.peer_changes += 1
                print(f"leader: replying to {self.link.peer} now (was {before}): its frames "
                      "are signed by the leader's vehicle", file=sys.stderr, flush=True)
        return rest

    def _vouches(self, msg: mavlink.MAVLink_message) -> bool:
        """Whether ``msg`` proves its sender is the leader's vehicle: correctly signed, fresh
        (the codec refused replays already) and from the vehicle's own ids. Only such a frame
        lets a listening link adopt its sender as the peer."""
        return (self.codec.signing and is_signed(msg)
                and (msg.get_srcSystem(), msg.get_srcComponent()) == (1, VEHICLE_COMPID))

    def send_setpoints(self) -> None:
        """Decide and send every setpoint in one datagram (one frame per UAV).

        With transit logging, each frame is recorded with the time just before the send.
        """
        self.watch_followers()
        t0 = time.thread_time()
        decision = self.brain.decide()
        if decision:
            self.decide_s.append((int(round(self.brain.stamp_s[0] * 1000)),
                                  time.thread_time() - t0))
        if self.sink is not None:
            if decision:
                self.sink(float(self.brain.stamp_s[0]), decision)
            return
        # each signed with the key of the UAV it is for, where keys are per link
        frames = [(sysid, self.codec.encode(msg, to=sysid)) for sysid, msg in decision]
        if not frames:
            return
        sent_ns = time.monotonic_ns()
        self.link.send(b"".join(f for _, f in frames))
        if self.cfg.transit_log is not None:
            self.sent += [(zlib.crc32(f), len(f), sent_ns, sysid) for sysid, f in frames]

    def watch_followers(self) -> None:
        """Report (in the log and the counters) followers lost or found again, on sim time."""
        own = self.brain.stamp_s[0]
        if np.isnan(own):
            return
        for i in range(1, NUM_UAVS):
            sysid, stamp = i + 1, self.brain.stamp_s[i]
            if np.isnan(stamp):
                continue  # never heard (or its state refused): nothing to lose yet
            silent = own - stamp >= FOLLOWER_LOST_S
            if silent and sysid not in self.lost_now:
                self.lost_now.add(sysid)
                self.lost_ever.add(sysid)
                print(f"leader: follower sysid {sysid} lost: no state since t={stamp:.1f} s "
                      f"(now t={own:.1f} s)", file=sys.stderr, flush=True)
            elif not silent and sysid in self.lost_now:
                self.lost_now.discard(sysid)
                print(f"leader: follower sysid {sysid} heard again at t={own:.1f} s",
                      file=sys.stderr, flush=True)

    def done(self) -> bool:
        """Whether ``stop_after`` decisions have been made."""
        return self.stop_after is not None and self.brain.decisions >= self.stop_after

    label = "leader"
    """who speaks in this process's error lines"""

    def run(self) -> None:
        """Greet the vehicle, then decide on the run's clock until done."""
        self.hello()
        if self.cfg.clock == "lockstep":
            self.run_lockstep()
        else:
            self.run_realtime()

    def run_lockstep(self) -> None:
        """Decide on each SYSTEM_TIME marker and echo it after the setpoints.

        A marker less than half a step after the last decided one is echoed without a
        decision (counted in ``extra_markers``): at most one decision per step.
        """
        half_step_ms = 500 * self.brain.mission.dt_s
        decided_ms = -math.inf
        while not self.done():
            msgs, self.pending = self.pending, []
            if not msgs:  # what arrived before the loop goes first: it may hold a marker
                msgs = self.take(self.link.recv(self.cfg.reply_timeout_s))
            for msg in msgs:
                if msg.get_type() == "SYSTEM_TIME":
                    if msg.time_boot_ms >= decided_ms + half_step_ms:
                        self.send_setpoints()
                        decided_ms = msg.time_boot_ms
                    else:
                        self.extra_markers += 1
                    echo = mavlink.MAVLink_system_time_message(0, msg.time_boot_ms)
                    self.link.send(self.codec.encode(echo))

    def run_realtime(self) -> None:
        """Decide as soon as a fresh uplink round is in, at the latest one step late.

        Followers report once per decision step, not in phase with any timer here, so the
        leader waits for every follower heard in the last two steps to deliver a state newer
        than its last decision (stale states would be off by a step of flight), and decides
        anyway after 1.25 steps of wall time. Heartbeat at 1 Hz of wall time.
        """
        period = self.brain.mission.dt_s / self.cfg.speedup
        deadline = time.monotonic() + period
        next_heartbeat = time.monotonic()
        decided_at_s = -np.inf
        while not self.done():
            now = time.monotonic()
            if now >= next_heartbeat:
                self.link.send(self.heartbeat_frame())
                next_heartbeat += 1.0
            # A fresh round counts only once the leader's own clock moved most of a step:
            # no flood of states, however fresh they look, buys a second decision.
            fresh = (self.brain.stamp_s[0] >= decided_at_s + 0.75 * self.brain.mission.dt_s
                     and self.brain.fresh_since(decided_at_s))
            if now >= deadline or fresh:
                self.send_setpoints()
                decided_at_s = self.brain.stamp_s[0]
                deadline = now + 1.25 * period
            try:
                self.take(self.link.recv(max(0.0, min(deadline, next_heartbeat)
                                             - time.monotonic())))
            except LinkTimeout:
                continue

    def counters(self) -> dict[str, int | list[int]]:
        """What the leader refused, by kind, its decisions, ``bad_packets`` in all, and the
        followers it lost (``lost_followers``, sysids)."""
        parse = {k: v for k, v in vars(self.codec.stats).items() if k != "frames_ok"}
        oversize = self.link.oversize
        bad = self.codec.stats.bad_packets + sum(self.brain.rejected.values()) + oversize
        return {**parse, **{f"rejected_{k}": v for k, v in self.brain.rejected.items()},
                "link_oversize": oversize, "extra_markers": self.extra_markers,
                "link_errors": self.link_errors, "peer_changes": self.peer_changes,
                "decisions": self.brain.decisions, "bad_packets": bad,
                "lost_followers": sorted(self.lost_ever)}

    def times(self) -> list[tuple[int, float, float]]:
        """Per decision: its time (ms), CPU seconds of the decision and of the forward pass
        alone (none for a scripted controller)."""
        infer = (self.brain.inference_s() if isinstance(self.brain, DecLeaderBrain)
                 else [t for p in self.timed for t in p.infer_s])
        return [(ms, d, infer[k] if k < len(infer) else 0.0)
                for k, (ms, d) in enumerate(self.decide_s)]

    def close(self) -> None:
        """Write the counters and the transit log, save the replay state, close the link."""
        # The launcher's SIGTERM may come while we are already closing: finish the writes.
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if self.cfg.counters_path is not None:
            path = Path(self.cfg.counters_path)
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_text(json.dumps(self.counters(), indent=2))
            os.replace(tmp, path)  # a reader never sees half a file
        if self.key_path is not None:
            persist_replay(self.key_path, ROLE, self.codec.replay_state())
        if self.cfg.transit_log is not None:
            Path(self.cfg.transit_log).write_text(json.dumps(self.sent))
        if self.cfg.times_path is not None:
            write_times(Path(self.cfg.times_path), self.times())
        self.link.close()


def main(argv: Iterable[str] | None = None) -> int:
    """Entry point: ``python -m leader_brain.runtime.leader_process --config leader.json``."""

    def build(args: argparse.Namespace) -> LeaderProcess:
        cfg = LeaderConfig.read(args.config)
        return LeaderProcess(cfg, open_link(cfg.companion_url, bind_port=cfg.companion_bind_port))

    return process_main("the swarm's leader process", argv, build,
                        errors=(LinkTimeout, ConnectionRefusedError, PolicyFileError))


if __name__ == "__main__":
    sys.exit(main())
