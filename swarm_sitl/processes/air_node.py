"""One UAV of a companion run: the airframe behind its autopilot, on the wall clock.

With ``swarm sitl --autopilot arduplane|px4`` in realtime, nothing of the SITL sits between
the policy and the autopilot: every UAV's firmware is a ``swarm follower`` process (the
deployable companion, ``follower_firmware.companion``) on this process's pseudo-terminal,
and the leader is ``swarm fly``. This process is the airframe and its autopilot: the backend
(kinematic or JSBSim) behind the autopilot personality
(:class:`~swarm_sitl.processes.airframe.Airframe`), stepped at the personality's 40 Hz on the
wall clock, as an autopilot runs on its own clock. It streams ``ATTITUDE``, ``VFR_HUD``,
``GLOBAL_POSITION_INT`` and ``LOCAL_POSITION_NED`` every loop step (ArduPilot streams
``ATTITUDE`` at up to 50 Hz), ``HEARTBEAT`` at 1 Hz and ``SYSTEM_TIME`` (GPS time: the host's
clock) at 2 Hz, and answers what the companion sends when it arrives. The companion's own
``SYSTEM_TIME`` (time 0) sets nothing, as on ArduPilot; nothing waits for the companion. The
follower's radio is served by the radio medium itself (``swarm_sitl.processes.air_radio``).

The start, on the run's side channel (``swarm_sitl.processes.wire``): HELLO once the follower
has spoken on the port; position telemetry only from the radio's FIX (every companion is on
its port: the GPS fix), so the six followers' firmware starts at one instant; physics held at
the initial state (and the personality's loops too, so nothing winds up) until the radio's GO
(the leader's first setpoint heard in the air) plus the warm-up. TRUTH goes to the radio every
0.05 s; FINISH is answered with counters, then the process exits once its follower has
closed the port (the launcher stops the followers first).
"""

from __future__ import annotations

import argparse
import math
import os
import select
import signal
import sys
import time
from collections.abc import Iterable
from pathlib import Path

from follower_firmware.autopilot.base import COMPANION_COMPID
from follower_firmware.link import mavlink
from follower_firmware.process import process_main
from swarm_sitl.autopilots.base import LOOP_HZ
from swarm_sitl.backends import BackendError
from swarm_sitl.processes import wire
from swarm_sitl.processes.airframe import Airframe
from swarm_sitl.processes.run_config import HOST, RunConfig

TELEMETRY_S = 1.0 / LOOP_HZ
"""every loop step (40 Hz): the follower flies on a state at most this old"""
SYSTEM_TIME_S = 0.5
TRUTH_S = 0.05
HELLO_S = 0.2
LINGER_S = 10.0
"""wall seconds the port stays open after FINISH, for the follower to be stopped first"""
NO_FIX = ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED")
"""what an autopilot without a GPS fix does not report"""


def tty_link_path(log_dir: str | Path, sysid: int) -> Path:
    """The stable name of airframe ``sysid``'s serial port (a symlink to its pty), known
    before the run starts, so the follower's ``--autopilot-link`` can name it."""
    return Path(log_dir) / f"autopilot{sysid}.tty"


class AirNode:
    """Airframe + personality on the wall clock, and its pty (module doc)."""

    def __init__(self, cfg: RunConfig, node: int) -> None:
        self.cfg = cfg
        self.node = node
        self.af = Airframe(cfg, node)
        self.sysid = self.af.sysid
        link = tty_link_path(cfg.log_dir, self.sysid)
        tmp = link.with_suffix(".tmp")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(os.ttyname(self.af._slave))
        tmp.replace(link)
        os.set_blocking(self.af.master, False)
        self.chan = wire.Channel(cfg.token_bytes, (HOST, cfg.vehicle_ports[node]), 1 << 20,
                                 peer=(HOST, cfg.radio_port))
        self.t0 = time.monotonic()
        self.port_open = True
        """the companion's end of the port is open (EIO once it closed)"""
        self.spoken = False
        """the companion has written to the port"""
        self.radio_heard = False
        self.fix = False
        self.go_epoch: float | None = None
        """``time.monotonic()`` of the flight's time 0 (the radio's GO)"""
        self.counts = {"tty_overruns": 0, "companion_time_ignored": 0}
        self.late_max_s = 0.0

    def now_s(self) -> float:
        """The autopilot's boot clock."""
        return time.monotonic() - self.t0

    @property
    def flying(self) -> bool:
        """Past the radio's GO and the warm-up: physics runs."""
        return self.go_epoch is not None and \
            time.monotonic() >= self.go_epoch + self.cfg.warmup_s / self.cfg.speedup

    # ------------------------------------------------------------------ loop
    def run(self) -> None:
        """Fly until the radio's FINISH."""
        next_telem = next_time = next_truth = next_hello = 0.0
        while True:
            step_s = (math.floor(self.af.now_s * LOOP_HZ + 1e-6) + 1) / LOOP_HZ
            sources: list[object] = [self.chan]
            if self.port_open:
                sources.append(self.af.master)
            wait = max(0.0, step_s - self.now_s())
            for src in select.select(sources, [], [], wait)[0]:  # type: ignore[type-var]
                if src is self.chan and self._from_radio():
                    return
                if src is self.af.master:
                    self._from_companion()
            now = self.now_s()
            due = math.floor(now * LOOP_HZ + 1e-6) / LOOP_HZ
            if due > self.af.now_s:
                # behind by more than a step: this process had no CPU for that long
                self.late_max_s = max(self.late_max_s, now - self.af.now_s - 1 / LOOP_HZ)
                if self.flying:
                    self.af.fly_to(due)
                else:
                    self.af.now_s = due  # held: the personality's loops wait with the physics
            t = self.af.now_s
            if self.spoken and t >= next_telem:
                next_telem = t + TELEMETRY_S
                self._telemetry(t)
            if self.spoken and t >= next_time:
                next_time = t + SYSTEM_TIME_S
                # GPS time, as an autopilot with a fix sends it: the host's clock is the UTC
                self._write([mavlink.MAVLink_system_time_message(int(time.time() * 1e6),
                                                                 int(t * 1000))])
            if t >= next_truth:
                next_truth = t + TRUTH_S
                flight_s = 0.0 if self.go_epoch is None else time.monotonic() - self.go_epoch
                self.chan.send(wire.truth_msg(self.node, flight_s, self.af.model.truth))
            if self.spoken and not self.radio_heard and t >= next_hello:
                next_hello = t + HELLO_S
                self.chan.send(wire.hello_msg(self.node))

    def _telemetry(self, t: float) -> None:
        af = self.af
        out = af.personality.telemetry(t, af.model.truth, af.throttle, af.model.air_data)
        self._write([m for m in out if self.fix or m.get_type() not in NO_FIX])

    def _write(self, msgs: list[mavlink.MAVLink_message]) -> None:
        """Onto the port; what the pty cannot take now is lost, as on a full serial line."""
        if not self.port_open:
            return
        data = b"".join(self.af.codec.encode(m) for m in msgs)
        try:
            os.write(self.af.master, data)
        except BlockingIOError:
            self.counts["tty_overruns"] += 1
        except OSError:
            self.port_open = False

    def _from_radio(self) -> bool:
        """One side-channel message; True on FINISH (answered with the counters)."""
        got = self.chan.receive()
        if got is None:
            return False
        msg = got[0]
        self.radio_heard = True
        if msg.kind == wire.FIX:
            self.fix = True
        elif msg.kind == wire.GO:
            self.go_epoch = msg.now_s
        elif msg.kind == wire.FINISH:
            self.chan.send(wire.counters_msg(self.node, self.counters()))
            self.linger()
            return True
        return False

    def linger(self) -> None:
        """After FINISH: hold the port open (reading and dropping) until the companion has
        closed its end (the launcher stops the followers first) or :data:`LINGER_S` passed,
        so no follower sees its autopilot's port fail at the end of a run."""
        deadline = time.monotonic() + LINGER_S
        while self.port_open and (left := deadline - time.monotonic()) > 0:
            if select.select([self.af.master], [], [], left)[0]:
                try:
                    os.read(self.af.master, 4096)
                except BlockingIOError:
                    continue
                except OSError:  # EIO: closed
                    self.port_open = False

    def _from_companion(self) -> None:
        af = self.af
        try:
            data = os.read(af.master, 4096)
        except BlockingIOError:
            return
        except OSError:  # EIO: the companion closed its end; the aircraft flies on
            self.port_open = False
            return
        af.release_port()  # the companion has it open now
        self.spoken = True
        replies: list[bytes] = []
        for frame in af.stream.feed(data):
            for msg in af.codec.parse(frame):
                if msg.get_type() == "SYSTEM_TIME" and msg.get_srcComponent() == COMPANION_COMPID:
                    self.counts["companion_time_ignored"] += 1  # time 0: sets nothing
                    continue
                replies += af.handle(msg)
        if replies and self.port_open:
            try:
                os.write(af.master, b"".join(replies))
            except BlockingIOError:
                self.counts["tty_overruns"] += 1

    def counters(self) -> wire.Counters:
        """For the summary: the autopilot's mode and what this process counted."""
        p = self.af.personality
        return {"autopilot": p.name, "autopilot_mode": int(p.mode),
                "autopilot_mode_changes": len(p.mode_changes), "autopilot_ignored": p.ignored,
                "bad_packets": self.af.codec.stats.bad_packets,
                "late_max_ms": int(self.late_max_s * 1000), **self.counts}

    @property
    def label(self) -> str:
        """Who speaks in an error line."""
        return f"autopilot {self.sysid}"

    def close(self) -> None:
        """Log the autopilot's report and counters; close the port and the side channel."""
        print(self.af.report(), flush=True)
        print(f"{self.label}: {self.counters()}", flush=True)
        os.close(self.af.master)
        self.af.release_port()
        self.chan.close()


def main(argv: Iterable[str] | None = None) -> int:
    """Entry point: ``python -m swarm_sitl.processes.air_node --config run.json --node N``."""

    def build(args: argparse.Namespace) -> AirNode:
        return AirNode(RunConfig.read(args.config), args.node)

    # The launcher stops us with SIGTERM: exit 128 + 15, as a vehicle process does.
    return process_main("one SITL airframe of a companion run", argv, build,
                        errors=(BackendError,), node=True, stopped_code=128 + signal.SIGTERM)


if __name__ == "__main__":
    sys.exit(main())
