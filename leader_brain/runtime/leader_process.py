"""The leader process: the swarm's only brain, on the leader UAV's companion link.

It hears follower states as ODOMETRY frames that the leader's vehicle relays from the
uplink, keeps each follower's last delivered state and its age, builds the env's
observation with :func:`leader_brain.runtime.observation.build_observation` (unchanged), runs the
numpy policy (or a scripted controller), and sends one SET_ATTITUDE_TARGET per UAV through
the leader's vehicle into the downlink. A follower that is no longer heard keeps getting
setpoints from its last known state (as the env does); a follower never heard gets none.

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
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.observation import build_observation
from leader_brain.runtime.view import LeaderView

UNHEARD_AGE_S = 1e3
"""age reported for a follower never heard (the observation clips it)"""
HELLO_PERIOD_S = 0.2
ROLE = "leader"
"""this process's name for its saved signing state"""
Act = Callable[[LeaderView], np.ndarray]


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
        from leader_brain.runtime.controllers import make_controller

        return make_controller(cfg.controller, mission)
    from leader_brain.runtime.policy import load_policy

    assert cfg.policy is not None  # __post_init__: exactly one of policy and controller
    policy = load_policy(cfg.policy)

    def act(view: LeaderView) -> np.ndarray:
        return policy.act_physical(build_observation(view, mission))

    return act


def firmware_params_of(mission: Mission) -> FirmwareParams:
    """The setpoint mapping's parameters, as the followers' firmware has them."""
    return FirmwareParams.for_swarm(
        d_com_m=mission.d_com_m, dt_s=mission.dt_s, a_v_max_mps2=mission.a_v_max_mps2,
        alpha_phi_max_radps2=mission.alpha_phi_max_radps2, w_max_radps=mission.w_max_radps,
        phi_max_rad=mission.phi_max_rad, v_cruise_mps=mission.cruise_speed_mps)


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

    def on_state(self, sysid: int, state: np.ndarray, time_s: float) -> None:
        """A state sample of UAV ``sysid`` arrived (older samples than held are ignored)."""
        i = sysid - 1
        if not 0 <= i < NUM_UAVS or not np.all(np.isfinite(state)):
            return
        if np.isnan(self.stamp_s[i]) or time_s >= self.stamp_s[i]:
            self.states[i] = state
            self.stamp_s[i] = time_s

    def fresh_since(self, time_s: float) -> bool:
        """Whether every follower heard within two steps has a state newer than ``time_s``."""
        own = self.stamp_s[0]
        if np.isnan(own):
            return False
        recent = self.stamp_s[1:] >= own - 2 * self.mission.dt_s
        return bool(recent.any() and np.all(self.stamp_s[1:][recent] > time_s))

    def view(self) -> LeaderView:
        """The env's LeaderView from what has been delivered; requires the own state."""
        now_s = self.stamp_s[0]
        heard = ~np.isnan(self.stamp_s[1:])
        age = np.where(heard, now_s - np.where(heard, self.stamp_s[1:], now_s), UNHEARD_AGE_S)
        followers = np.where(heard[:, None], self.states[1:], self.states[0])
        heading = (self.states[0, 2] if self.mission.slot_frame == "leader"
                   else self.ref_heading_rad)
        return LeaderView(self.states[None, 0].copy(), followers[None], age[None],
                          np.array([heading]), self.target, self.obstacle)

    def decide(self) -> list[tuple[int, mavlink.MAVLink_message]]:
        """(sysid, SET_ATTITUDE_TARGET) for the leader and every follower heard so far."""
        if np.isnan(self.stamp_s[0]):
            return []
        actions = np.asarray(self.act(self.view()), dtype=float).reshape(NUM_UAVS, 2)
        self.decisions += 1
        time_ms = int(round(self.stamp_s[0] * 1000))
        out = []
        for i in range(NUM_UAVS):
            if np.isnan(self.stamp_s[i]):
                continue
            a_v, alpha = (float(v) for v in actions[i])
            out.append((i + 1, setpoint_message(i + 1, a_v, alpha, float(self.states[i, 5]),
                                                self.params, time_ms)))
        return out


class LeaderProcess:
    """The brain on a MAVLink link to the leader's vehicle."""

    def __init__(self, cfg: LeaderConfig, link: Link) -> None:
        self.cfg = cfg
        mission = Mission.from_json(json.dumps(cfg.mission))
        self.brain = LeaderBrain(mission, cfg.target, cfg.obstacle, cfg.ref_heading_rad,
                                 make_act(cfg, mission))
        self.link = link
        self.key_path = Path(cfg.key_file) if cfg.key_file is not None else None
        signing = (None if self.key_path is None
                   else signing_for(self.key_path, ROLE, COMPANION_LINK))
        # One codec signs what goes out and checks what comes in (parsing ignores its ids).
        self.codec = MavCodec(1, LEADER_COMPID, signing=signing)
        self.sent: list[tuple[int, int, int, int]] = []
        self.pending: list[mavlink.MAVLink_message] = []
        """messages that arrived with the vehicle's first answer"""

    def _heartbeat(self) -> bytes:
        return self.codec.encode(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink.MAV_STATE_ACTIVE, 3))

    def hello(self) -> None:
        """Say hello until the vehicle speaks, then take in what it said."""
        deadline = time.monotonic() + self.cfg.reply_timeout_s
        while time.monotonic() < deadline:
            self.link.send(self._heartbeat())
            try:
                data = self.link.recv(HELLO_PERIOD_S)
            except LinkTimeout:
                continue
            self.pending = self.take(data)
            return
        raise LinkTimeout(f"the leader's vehicle never answered within "
                          f"{self.cfg.reply_timeout_s:.0f} s")

    def take(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """Parse one datagram from the vehicle, keep the states; return the other messages."""
        rest = []
        for msg in self.codec.parse(data):
            if msg.get_type() == "ODOMETRY":
                sysid, state, time_s = state_from_message(msg)
                self.brain.on_state(sysid, state, time_s)
            else:
                rest.append(msg)
        return rest

    def send_setpoints(self) -> None:
        """Decide and send every setpoint in one datagram (one frame per UAV).

        With transit logging, each frame is recorded with the time just before the send.
        """
        frames = [(sysid, self.codec.encode(msg)) for sysid, msg in self.brain.decide()]
        if not frames:
            return
        sent_ns = time.monotonic_ns()
        self.link.send(b"".join(f for _, f in frames))
        if self.cfg.transit_log is not None:
            self.sent += [(zlib.crc32(f), len(f), sent_ns, sysid) for sysid, f in frames]

    def run_lockstep(self) -> None:
        """Decide on each SYSTEM_TIME marker and echo it after the setpoints."""
        while True:
            msgs, self.pending = self.pending, []
            msgs += self.take(self.link.recv(self.cfg.reply_timeout_s))
            for msg in msgs:
                if msg.get_type() == "SYSTEM_TIME":
                    self.send_setpoints()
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
        while True:
            now = time.monotonic()
            if now >= next_heartbeat:
                self.link.send(self._heartbeat())
                next_heartbeat += 1.0
            if now >= deadline or self.brain.fresh_since(decided_at_s):
                self.send_setpoints()
                decided_at_s = self.brain.stamp_s[0]
                deadline = now + 1.25 * period
            try:
                self.take(self.link.recv(max(0.0, min(deadline, next_heartbeat)
                                             - time.monotonic())))
            except LinkTimeout:
                continue

    def close(self) -> None:
        """Write the transit log, save the signing replay state and close the link."""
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
    proc = LeaderProcess(cfg, open_link(cfg.companion_url))
    # Everything built so far (pymavlink's tables, numpy) lives for the whole run: keep it
    # out of the cyclic collector's scans, which otherwise stall the realtime loop.
    gc.freeze()
    try:
        proc.hello()
        if cfg.clock == "lockstep":
            proc.run_lockstep()
        else:
            proc.run_realtime()
    except LinkTimeout as exc:
        print(f"leader: {exc}", file=sys.stderr)
        return 1
    finally:
        proc.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
