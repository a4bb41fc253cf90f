"""The follower firmware's side of the autopilot's serial port, as a vehicle backend.

With ``--autopilot arduplane|px4`` the vehicle process is the companion computer: it runs
the follower firmware as before, but its "physics" is this link. :meth:`AutopilotLink.advance`
hands the firmware's command to the autopilot adapter (``follower_firmware.autopilot``) once
per model substep (0.1 s: the adapter's 10 Hz stream), writes the adapter's messages to the
autopilot's serial port (a pty opened as ``serial:PATH:921600``) as ``(sysid, 191)``,
signed, then ``SYSTEM_TIME`` with the end of the substep; it reads the autopilot's answers
and telemetry up to the autopilot's own ``SYSTEM_TIME``
(``swarm_sitl.processes.airframe``). The state
the firmware flies on, reports in its uplink and the radio places the UAV by is the
autopilot's telemetry (:class:`~follower_firmware.autopilot.estimate.TelemetryEstimate`),
and so is what its telemetry tells the ground station: height, climb, pitch and throttle as
the autopilot reports them.

Before the first exchange the link sends ``SETUP_SIGNING`` with the swarm key (the wired
port is the secure link the message needs); every later frame is signed.
"""

from __future__ import annotations

import time

import numpy as np

from follower_firmware.autopilot import AdapterConfig, make_adapter
from follower_firmware.autopilot.base import AUTOPILOT_COMPID, COMPANION_COMPID
from follower_firmware.autopilot.estimate import TelemetryEstimate
from follower_firmware.autopilot.stream import FrameStream
from follower_firmware.link import Link, LinkTimeout, MavCodec, Signing, mavlink, open_link
from follower_firmware.params import FirmwareParams
from follower_firmware.surfaces import SurfaceGains
from follower_firmware.telemetry import AirData
from swarm_sitl.autopilots.base import LOOP_HZ
from swarm_sitl.backends import BackendError
from swarm_sitl.model.dynamics import ModelParams
from swarm_sitl.processes.airframe import pty_path_file
from swarm_sitl.processes.run_config import RunConfig

OPEN_TIMEOUT_S = 60.0
"""wall seconds to wait for the airframe process to open its port"""
BAUD = 921600
COMPANION_LINK_ID = 5
"""the signing link id of the companion's frames to its autopilot"""


class AutopilotLink:
    """A :class:`~swarm_sitl.backends.VehicleBackend` that flies through an autopilot."""

    def __init__(self, cfg: RunConfig, node: int, fw_params: FirmwareParams,
                 signing_key: bytes | None) -> None:
        self.sysid = node + 1
        sc = cfg.load_scenario()
        self.params = ModelParams.from_config(sc.model)
        self.reply_timeout_s = cfg.reply_timeout_s
        lim = self.params.limits
        # the airframe's cruise throttle (PX4's FW_THR_TRIM as set for it) and the rate
        # the personality's loop samples setpoints at, as an integrator would set them
        trim = SurfaceGains().throttle_trim if cfg.backend == "jsbsim" else 0.5
        self.adapter = make_adapter(cfg.autopilot, self.sysid, fw_params, AdapterConfig(
            v_min_mps=lim.v_min_mps, v_max_mps=lim.v_max_mps, thrust_trim=trim,
            rate_loop_hz=LOOP_HZ))
        self.estimate = TelemetryEstimate(cfg.load_episode().setup.state[0, node])
        self.codec = MavCodec(self.sysid, COMPANION_COMPID, signing=None if signing_key is None
                              else Signing(signing_key, COMPANION_LINK_ID))
        self.stream = FrameStream()
        self.now_s = 0.0
        self.port = self._open(cfg)
        if signing_key is not None:
            self.port.send(self.codec.encode(mavlink.MAVLink_setup_signing_message(
                target_system=self.sysid, target_component=AUTOPILOT_COMPID,
                secret_key=list(signing_key), initial_timestamp=0)))
        self._exchange([], 0.0)

    def _open(self, cfg: RunConfig) -> Link:
        path_file = pty_path_file(cfg.log_dir, self.sysid)
        deadline = time.monotonic() + OPEN_TIMEOUT_S
        while not path_file.exists():
            if time.monotonic() > deadline:
                raise BackendError(f"autopilot {self.sysid} never opened its serial port "
                                   f"({path_file} missing after {OPEN_TIMEOUT_S:.0f} s)")
            time.sleep(0.02)
        return open_link(f"serial:{path_file.read_text().strip()}:{BAUD}")

    @property
    def truth(self) -> np.ndarray:
        """The state as the autopilot reports it."""
        return self.estimate.state

    @property
    def air_data(self) -> AirData | None:
        """Height, climb, pitch, ground velocity and throttle as the autopilot reports them
        (None until it has): what the companion forwards to the ground station."""
        return self.estimate.air_data

    def draw(self) -> None:
        """Nothing: the airframe process draws its own noise."""

    def advance(self, command: tuple[float, float], params: ModelParams) -> None:
        """Fly ``params.dt_s`` through the autopilot (see :meth:`fly_to`)."""
        self.fly_to(command, self.now_s + params.dt_s)

    def fly_to(self, command: tuple[float, float], end_s: float) -> None:
        """Fly to simulation time ``end_s`` under ``command``, one exchange per model
        substep (the adapter's stream rate); nothing if the link is there already."""
        dt = self.params.dt_s / self.params.substeps
        while self.now_s < end_s - 1e-6:
            msgs = self.adapter.step(self.now_s, command, self.estimate.state,
                                     self.estimate.air_data)
            self._exchange([self.codec.encode(m) for m in msgs], min(dt, end_s - self.now_s))

    def _exchange(self, frames: list[bytes], dt_s: float) -> None:
        end_ms = int(round((self.now_s + dt_s) * 1000))
        marker = mavlink.MAVLink_system_time_message(0, end_ms)
        self.port.send(b"".join(frames) + self.codec.encode(marker))
        deadline = time.monotonic() + self.reply_timeout_s
        while True:
            try:
                data = self.port.recv(max(0.0, deadline - time.monotonic()))
            except LinkTimeout as exc:
                raise BackendError(f"autopilot {self.sysid} did not answer at "
                                   f"t={end_ms / 1000:.1f} s within "
                                   f"{self.reply_timeout_s:.0f} s") from exc
            done = False
            for frame in self.stream.feed(data):
                for msg in self.codec.parse(frame):
                    if (msg.get_srcSystem(), msg.get_srcComponent()) != \
                            (self.sysid, AUTOPILOT_COMPID):
                        continue
                    if msg.get_type() == "SYSTEM_TIME" and msg.time_boot_ms == end_ms:
                        done = True
                    self.adapter.receive(msg, end_ms / 1000)
                    self.estimate.update(msg)
            if done:
                self.now_s = end_ms / 1000
                return

    def close(self) -> None:
        """Close the serial port (the airframe process then ends)."""
        self.port.close()
