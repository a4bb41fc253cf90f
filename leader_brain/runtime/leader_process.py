"""The leader process: the swarm's only brain, on the leader UAV's companion link.

It hears follower states as ODOMETRY frames that the leader's vehicle relays from the
uplink, keeps each follower's last delivered state and its age, builds the env's
observation with :func:`leader_brain.runtime.observation.build_observation` (unchanged), runs the
numpy policy (or a scripted controller), and sends one SET_ATTITUDE_TARGET per UAV through
the leader's vehicle into the downlink. A follower that is no longer heard keeps getting
setpoints from its last known state (as the env does); a follower never heard gets none.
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
import gc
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
from types import FrameType
from typing import Any

import numpy as np

from follower_firmware.keys import persist_replay, signing_for
from follower_firmware.link import COMPANION_LINK, Link, LinkTimeout, MavCodec, mavlink, open_link
from follower_firmware.messages import LEADER_COMPID, setpoint_message, state_from_message
from follower_firmware.params import FirmwareParams
from follower_firmware.swarm import NUM_UAVS
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.pilot import make_policy_pilot
from leader_brain.runtime.policy import load_policy
from leader_brain.runtime.view import (
    MAX_PREDICTION_S,
    LeaderView,
    Limits,
    align_to_leader,
    predict,
    track_drift,
)

POSITION_LIMIT_M = 1e5
ENVELOPE_MARGIN = 1.5
"""states beyond the limits times this (or below v_min divided by it) are not flights"""
FUTURE_SLACK_STEPS = 2
"""a follower's state may be stamped at most this many decision steps after the leader's"""
REJECT_KINDS = ("unknown_sysid", "non_finite", "out_of_envelope", "future")
UNHEARD_AGE_S = 1e3
"""age reported for a follower never heard (the observation clips it)"""
HELLO_PERIOD_S = 0.2
FOLLOWER_LOST_S = 2.0
"""simulation seconds without a state from a follower heard before: reported lost (four
decision steps: one late uplink round is not a loss)"""
SENT_KEPT = 2 + int(math.ceil(MAX_PREDICTION_S / 0.1))
"""decisions remembered for the prediction (enough for its horizon at any dt >= 0.1 s)"""
ROLE = "leader"
"""this process's name for its saved signing state"""
Act = Callable[[LeaderView], np.ndarray]
Decision = list[tuple[int, mavlink.MAVLink_message]]
"""(sysid, SET_ATTITUDE_TARGET) per UAV commanded in one decision"""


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
        return cls(**data)


def make_act(cfg: LeaderConfig, mission: Mission) -> Act:
    """The decision function: view -> physical actions ``(N, 6, 2)``."""
    if cfg.controller is not None:
        return make_controller(cfg.controller, mission)
    assert cfg.policy is not None  # __post_init__: exactly one of policy and controller
    return make_policy_pilot(load_policy(cfg.policy), mission)


def firmware_params_of(mission: Mission) -> FirmwareParams:
    """The setpoint mapping's parameters, as the followers' firmware has them."""
    return FirmwareParams.for_swarm(
        limits=mission.limits, d_com_m=mission.d_com_m, dt_s=mission.dt_s,
        v_cruise_mps=mission.cruise_speed_mps, substep_s=mission.dt_s / mission.substeps)


class LeaderBrain:
    """The last delivered state of every UAV and the decision on it. No I/O."""

    def __init__(self, mission: Mission, target: Iterable[float], obstacle: Iterable[float],
                 ref_heading_rad: float, act: Act) -> None:
        self.mission = mission
        self.act = act
        self.target = np.asarray(tuple(target), dtype=float)[None, :]
        self.obstacle = np.asarray(tuple(obstacle), dtype=float)[None, :]
        self.ref_heading_rad = float(ref_heading_rad)
        self.states = np.zeros((NUM_UAVS, 6))
        self.stamp_s = np.full(NUM_UAVS, np.nan)
        """sample time of each UAV's last delivered state; NaN = never heard"""
        self.params = firmware_params_of(mission)
        self.decisions = 0
        self.sent = np.zeros((1, SENT_KEPT, NUM_UAVS - 1, 2))
        self.sent_s = np.full((1, SENT_KEPT), -np.inf)
        """the followers' setpoints of the last decisions and their times, for the prediction"""
        self.limits = Limits.of(mission)
        self.drift = np.zeros((1, 2))
        """the drift estimate from the own track (``view.track_drift``), as the env keeps it"""
        self.rejected = dict.fromkeys(REJECT_KINDS, 0)
        """state samples refused, by kind (see :meth:`on_state`)"""

    def _rejects(self, sysid: int, values: list[float], time_s: float) -> str | None:
        """Why a state sample (as floats) must not be used (a ``rejected`` key), or None."""
        m, lim = self.mission, self.mission.limits
        if not 1 <= sysid <= NUM_UAVS:
            return "unknown_sysid"
        if not (all(map(math.isfinite, values)) and math.isfinite(time_s)):
            return "non_finite"
        x, y, _, phi, v, w = values
        if (max(abs(x), abs(y)) > POSITION_LIMIT_M
                or not ENVELOPE_MARGIN ** -1 * lim.v_min_mps <= v <= ENVELOPE_MARGIN * lim.v_max_mps
                or abs(phi) > ENVELOPE_MARGIN * lim.phi_max_rad
                or abs(w) > ENVELOPE_MARGIN * lim.w_max_radps):
            return "out_of_envelope"
        if sysid != 1 and time_s > self.stamp_s[0] + FUTURE_SLACK_STEPS * m.dt_s:
            return "future"  # also when no own state yet: NaN compares false, so it is kept
        return None

    def on_state(self, sysid: int, state: np.ndarray, time_s: float) -> None:
        """A state sample of UAV ``sysid`` arrived (older samples than held are ignored).

        Samples that are not finite, outside the flight envelope, or stamped more than two
        steps after the leader's own latest state are rejected and counted in
        :attr:`rejected`; a follower state held from before the leader's first own state
        that turns out to be stamped in its future is dropped the same way.
        """
        # checked as Python floats: numpy's cost per call on six numbers is most of the time
        values = np.asarray(state, dtype=float).tolist()
        why = self._rejects(sysid, values, time_s)
        if why is not None:
            self.rejected[why] += 1
            return
        i = sysid - 1
        held = float(self.stamp_s[i])
        # A sample that repeats the last one carries no track: so is the SITL vehicle's
        # state while its physics waits out the warm-up, whose clock runs meanwhile.
        if i == 0 and time_s > held and values != self.states[0].tolist():
            self.drift = track_drift(self.drift, self.states[None, 0], state[None],
                                     time_s - held)
        if not time_s < held:  # also when never heard (NaN)
            self.states[i] = state
            self.stamp_s[i] = time_s
        if i == 0:
            future = self.stamp_s[1:] > time_s + FUTURE_SLACK_STEPS * self.mission.dt_s
            if future.any():
                self.rejected["future"] += int(future.sum())
                self.stamp_s[1:][future] = np.nan

    def fresh_since(self, time_s: float) -> bool:
        """Whether every follower heard within two steps has a state newer than ``time_s``."""
        own = self.stamp_s[0]
        if np.isnan(own):
            return False
        recent = self.stamp_s[1:] >= own - 2 * self.mission.dt_s
        return bool(recent.any() and np.all(self.stamp_s[1:][recent] > time_s))

    def view(self) -> LeaderView:
        """The env's LeaderView from what has been delivered; requires the own state.

        Followers are predicted from their samples (or from the first decision, if later) to
        ``command_delay_s`` past now under the setpoints sent since
        (``leader_brain.runtime.view.predict``), then placed relative to the leader at that
        instant (``align_to_leader``), as the env does.
        """
        now_s = self.stamp_s[0]
        heard = ~np.isnan(self.stamp_s[1:])
        stamp = np.where(heard, self.stamp_s[1:], now_s)
        age = np.where(heard, now_s - stamp, UNHEARD_AGE_S)
        followers = np.where(heard[:, None], self.states[1:], self.states[0])
        delay = self.mission.command_delay_s
        # Only over the time it has been commanding: before its first setpoint it does not
        # know how they flew (in SITL their physics waits out the warm-up).
        first = self.sent_s[0, np.isfinite(self.sent_s[0])].min(initial=now_s)
        guess = predict(followers[None], np.maximum(stamp, first)[None],
                        np.array([now_s + delay]), self.sent, self.sent_s, self.limits,
                        delay)[0]
        followers = np.where(heard[:, None], guess, followers)
        followers = align_to_leader(followers, self.states[0], delay)
        heading = (self.states[0, 2] if self.mission.slot_frame == "leader"
                   else self.ref_heading_rad)
        return LeaderView(self.states[None, 0].copy(), followers[None], age[None],
                          np.array([heading]), self.target, self.obstacle, self.drift.copy())

    def decide(self) -> Decision:
        """(sysid, SET_ATTITUDE_TARGET) for the leader and every follower heard so far."""
        if np.isnan(self.stamp_s[0]):
            return []
        view = self.view()
        return self.setpoints(self.act(view), view)

    def setpoints(self, actions: np.ndarray, view: LeaderView) -> Decision:
        """One decision's messages from physical actions ``(1, 6, 2)`` decided on ``view``
        (counted, and their targets kept for the followers' prediction).

        Each carries its targets (``follower_firmware.messages``) from what the leader believes
        of the vehicle when the setpoint takes effect: its own state now, each follower as
        the view predicts it (speed and roll rate do not depend on the alignment).
        """
        actions = np.asarray(actions, dtype=float).reshape(NUM_UAVS, 2)
        believed = np.concatenate([self.states[:1], view.followers[0]], axis=0)
        targets = self.limits.targets(believed, actions)
        slot = self.decisions % SENT_KEPT
        self.sent[0, slot], self.sent_s[0, slot] = targets[1:], self.stamp_s[0]
        self.decisions += 1
        time_ms = int(round(self.stamp_s[0] * 1000))
        # as Python floats at once: numpy's per-element access costs more than the messages
        heard = (~np.isnan(self.stamp_s)).tolist()
        w_now, v_end = believed[:, 5].tolist(), targets[:, 0].tolist()
        return [(i + 1, setpoint_message(i + 1, a_v, alpha, w_now[i], self.params, time_ms,
                                         v_end_mps=v_end[i]))
                for i, (a_v, alpha) in enumerate(actions.tolist()) if heard[i]]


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
        self.brain = LeaderBrain(mission, cfg.target, cfg.obstacle, cfg.ref_heading_rad,
                                 make_act(cfg, mission))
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
        """Keep the states among parsed messages; return the other messages."""
        rest = []
        for msg in msgs:
            if msg.get_type() == "ODOMETRY":
                try:
                    sysid, state, time_s = state_from_message(msg)
                except ValueError:
                    self.brain.rejected["non_finite"] += 1
                    continue
                self.brain.on_state(sysid, state, time_s)
            else:
                rest.append(msg)
        return rest

    def send_setpoints(self) -> None:
        """Decide and send every setpoint in one datagram (one frame per UAV).

        With transit logging, each frame is recorded with the time just before the send.
        """
        self.watch_followers()
        decision = self.brain.decide()
        if self.sink is not None:
            if decision:
                self.sink(float(self.brain.stamp_s[0]), decision)
            return
        frames = [(sysid, self.codec.encode(msg)) for sysid, msg in decision]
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
                "link_errors": self.link_errors,
                "decisions": self.brain.decisions, "bad_packets": bad,
                "lost_followers": sorted(self.lost_ever)}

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
        self.link.close()


def _stop(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(0)


def main(argv: Iterable[str] | None = None) -> int:
    """Entry point: ``python -m leader_brain.runtime.leader_process --config leader.json``."""
    parser = argparse.ArgumentParser(description="the swarm's leader process")
    parser.add_argument("--config", required=True)
    args = parser.parse_args(list(argv) if argv is not None else None)
    cfg = LeaderConfig.read(args.config)
    signal.signal(signal.SIGTERM, _stop)
    proc = LeaderProcess(cfg, open_link(cfg.companion_url, bind_port=cfg.companion_bind_port))
    # Everything built so far (pymavlink's tables, numpy) lives for the whole run: keep it
    # out of the cyclic collector's scans, which otherwise stall the realtime loop.
    gc.freeze()
    try:
        proc.hello()
        if cfg.clock == "lockstep":
            proc.run_lockstep()
        else:
            proc.run_realtime()
    except (LinkTimeout, ConnectionRefusedError) as exc:
        print(f"leader: {exc}", file=sys.stderr)
        return 1
    finally:
        proc.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
