"""One SITL airframe behind its autopilot: the vehicle backend and an autopilot personality.

``python -m swarm_sitl.processes.airframe --config run.json --node I`` runs for runs flown with
``--autopilot arduplane|px4``. It opens a pseudo-terminal pair (Python's ``pty``), writes the
follower side's device path to ``LOG_DIR/autopilotN.pty`` and speaks MAVLink on it as the
autopilot (system N, component 1): exactly the serial port between an autopilot and its
companion computer. The follower firmware (the vehicle process,
``swarm_sitl.processes.vehicle``) opens that device as ``serial:PATH:921600``.

Lockstep on simulation time: every exchange the companion writes its messages, then
``SYSTEM_TIME`` with ``time_boot_ms`` = the time to fly to. The personality takes the
messages at its current time, flies its loop at ``LOOP_HZ`` to that time (physics held
through the run's warm-up, noise drawn at each decision step as the vehicle process does),
and answers with its acks and telemetry, then ``SYSTEM_TIME`` of the new time (its
``time_unix_usec`` the host clock, as an autopilot with a GPS fix sends its GPS-set
clock). So the personality's hold times and failsafes run on simulation time. On JSBSim
the personality
flies the airframe's surfaces itself (its attitude controllers, TECS or rate loop and servo
loops, ``swarm_sitl.autopilots.air``) and its telemetry reports the FDM's height, climb
and pitch; on the planar model its loops end in the model's ``(a_v, alpha_phi)``.

Signing: the personality starts without a key and accepts every frame, like a fresh
autopilot; a ``SETUP_SIGNING`` for its system installs the key, after which it signs every
frame and takes signed ones only (the companion sends it over this wired link first).
"""

from __future__ import annotations

import argparse
import os
import select
import sys
import threading
import time
import tty
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, cast

from follower_firmware.autopilot.base import COMPANION_COMPID
from follower_firmware.framing import FrameStream
from follower_firmware.link import MavCodec, Signing, mavlink
from follower_firmware.swarm import NUM_UAVS
from swarm_sitl.autopilots import make_personality
from swarm_sitl.autopilots.base import LOOP_HZ
from swarm_sitl.backends import BackendError, make_backend
from swarm_sitl.processes.run_config import RunConfig

IDLE_LIMIT_S = 60.0
"""wall seconds without a word from the companion before the airframe gives up"""
AIRFRAME_LINK_ID = 4
"""the signing link id of the autopilot's frames"""
_EPS = 1e-9

if TYPE_CHECKING:  # jsbsim is imported only by runs that choose it
    from swarm_sitl.backends.jsbsim_fdm import JsbsimBackend


class AirframeError(RuntimeError):
    """The airframe cannot go on (the companion went silent)."""


def pty_path_file(log_dir: str | Path, sysid: int) -> Path:
    """Where airframe ``sysid`` writes the device path of its serial port."""
    return Path(log_dir) / f"autopilot{sysid}.pty"


class Airframe:
    """Backend + personality + the autopilot's end of the serial port."""

    def __init__(self, cfg: RunConfig, node: int) -> None:
        self.cfg = cfg
        self.sysid = node + 1
        sc = cfg.load_scenario()
        self.model = make_backend(cfg.backend, sc, cfg.load_episode(), node)
        truth = self.model.truth
        self.personality = make_personality(cfg.autopilot, self.sysid, sc,
                                            (float(truth[0]), float(truth[1])),
                                            tc_scale=cfg.autopilot_tc_scale)
        self.fdm: JsbsimBackend | None = cast("JsbsimBackend", self.model) \
            if cfg.backend == "jsbsim" else None
        """an airframe with pitch and height: the personality flies its own surfaces there"""
        self.throttle = 0.0
        self.codec = MavCodec(self.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1)
        self.stream = FrameStream()
        self.now_s = 0.0
        self.command = (0.0, 0.0)
        self.loop_dt_s = 1.0 / LOOP_HZ
        self.fine = self.model.params._replace(dt_s=self.loop_dt_s, substeps=1)
        self.loop_steps = 0
        """loop steps flown since the end of the warm-up"""
        self.gps_time = True
        """whether its SYSTEM_TIME carries UNIX time (a GPS fix); False: one without"""
        self.master, self._slave = os.openpty()
        self._slave_lock = threading.Lock()
        """serve() and release_port() may both close the slave end: only one of them does"""
        tty.setraw(self._slave)
        path = pty_path_file(cfg.log_dir, self.sysid)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(os.ttyname(self._slave))
        tmp.replace(path)

    # ------------------------------------------------------------------ flight
    def fly_to(self, end_s: float) -> None:
        """Run the personality's loop and the physics from now to ``end_s``."""
        steps = int(round((end_s - self.now_s) * LOOP_HZ))
        per_decision = int(round(self.cfg.dt_s * LOOP_HZ))
        for _ in range(max(0, steps)):
            if self.fdm is not None:
                self._air_step(self.fdm)
            else:
                truth = self.model.truth
                self.command = self.personality.control(self.now_s, truth)
                self.throttle = self.personality.throttle_of(self.command[0])
                if self.now_s >= self.cfg.warmup_s - _EPS:
                    if self.loop_steps % per_decision == 0:
                        self.model.draw()
                    self.model.advance(self.command, self.fine)
                    self.loop_steps += 1
            self.now_s += self.loop_dt_s
        self.now_s = end_s

    def _air_step(self, model: JsbsimBackend) -> None:
        """One loop step on the FDM: the personality's demand flown by its servo loops."""
        per_decision = int(round(self.cfg.dt_s * LOOP_HZ))
        demand = self.personality.control_air(self.now_s, model.truth, model.air_state,
                                              self.loop_dt_s)
        self.throttle = demand.throttle
        if self.now_s >= self.cfg.warmup_s - _EPS:
            if self.loop_steps % per_decision == 0:
                model.draw()
            servo = self.personality.servo
            model.advance_with(lambda air, dt_s: servo.step(demand, air, dt_s),
                               self.loop_dt_s)
            self.loop_steps += 1

    def handle(self, msg: mavlink.MAVLink_message) -> list[bytes]:
        """One message from the companion; the frames to answer with."""
        kind = msg.get_type()
        if kind == "SETUP_SIGNING" and msg.target_system == self.sysid:
            self.codec = MavCodec(self.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1,
                                  signing=Signing(bytes(msg.secret_key), AIRFRAME_LINK_ID))
            return []
        if kind == "SYSTEM_TIME" and msg.get_srcComponent() == COMPANION_COMPID:
            self.fly_to(msg.time_boot_ms / 1000)
            out = self.personality.telemetry(self.now_s, self.model.truth, self.throttle,
                                             self.model.air_data)
            # GPS time, as an autopilot with a fix sends it (ArduPilot's RTC from GPS): the
            # host's clock is the SITL's UTC; without a fix, 0
            unix_us = int(time.time() * 1e6) if self.gps_time else 0
            out.append(mavlink.MAVLink_system_time_message(unix_us, msg.time_boot_ms))
            return [self.codec.encode(m) for m in out]
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.sysid):
            return []
        return [self.codec.encode(m) for m in
                self.personality.receive(msg, self.now_s, self.model.truth)]

    def serve(self) -> None:
        """Answer the companion until it closes its end of the port."""
        while True:
            if not select.select([self.master], [], [], IDLE_LIMIT_S)[0]:
                raise AirframeError(f"no word from the companion for {IDLE_LIMIT_S:.0f} s")
            try:
                data = os.read(self.master, 4096)
            except OSError:  # EIO: the companion closed the port, the run is over
                return
            self.release_port()  # the companion has it open now; its close ends us
            for frame in self.stream.feed(data):
                for msg in self.codec.parse(frame):
                    for reply in self.handle(msg):
                        os.write(self.master, reply)

    def release_port(self) -> None:
        """Close this side's copy of the companion's end of the port, so that serve() ends
        once no companion holds it (also one that opened it and died without a word)."""
        with self._slave_lock:
            fd, self._slave = self._slave, -1
        if fd >= 0:
            os.close(fd)

    def report(self) -> str:
        """One line for the log: mode changes and what was refused."""
        p = self.personality
        changes = ", ".join(f"{t:.2f}s->{m}" for t, m in p.mode_changes)
        return (f"autopilot {self.sysid} ({p.name}): mode changes [{changes}], ignored "
                f"{p.ignored}, bad frames {self.codec.stats.bad_packets}, "
                f"skipped {self.stream.skipped}")


def main(argv: Iterable[str] | None = None) -> int:
    """Entry point (see the module doc)."""
    parser = argparse.ArgumentParser(description="one SITL airframe behind its autopilot")
    parser.add_argument("--config", required=True)
    parser.add_argument("--node", type=int, required=True, choices=range(NUM_UAVS))
    args = parser.parse_args(list(argv) if argv is not None else None)
    airframe = Airframe(RunConfig.read(args.config), args.node)
    try:
        airframe.serve()
    except (AirframeError, BackendError) as exc:
        print(f"autopilot {airframe.sysid}: {exc}", file=sys.stderr)
        return 1
    finally:
        print(airframe.report())
        os.close(airframe.master)
    return 0


if __name__ == "__main__":
    sys.exit(main())
