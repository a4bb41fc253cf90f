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
from follower_firmware.autopilot.estimate import TelemetryEstimate
from follower_firmware.companion.autopilot_port import AutopilotPort
from follower_firmware.link import Link, LinkTimeout, open_link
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


class AutopilotLink:
    """A :class:`~swarm_sitl.backends.VehicleBackend` that flies through an autopilot, by
    the companion's own :class:`~follower_firmware.companion.autopilot_port.AutopilotPort`."""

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
        adapter = make_adapter(cfg.autopilot, self.sysid, fw_params, AdapterConfig(
            v_min_mps=lim.v_min_mps, v_max_mps=lim.v_max_mps, thrust_trim=trim,
            rate_loop_hz=LOOP_HZ))
        self.ap = AutopilotPort(self._open(cfg), adapter,
                                TelemetryEstimate(cfg.load_episode().setup.state[0, node]),
                                signing_key)
        self.adapter = adapter
        self.estimate = self.ap.estimate
        self.port = self.ap.link
        self.codec = self.ap.codec
        self.now_s = 0.0
        self.ap.setup_signing()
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
    def reported(self) -> np.ndarray:
        """The state the companion reports to the leader: the autopilot's estimate as it is
        (ArduPlane's and PX4's own loops hold no reference of the swarm firmware's)."""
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
            end_ms = int(round((self.now_s + min(dt, end_s - self.now_s)) * 1000))
            self.ap.step(self.now_s, command, marker_ms=end_ms)
            self._await(end_ms)

    def _exchange(self, frames: list[bytes], dt_s: float) -> None:
        """Write ``frames`` and the marker ``dt_s`` ahead; read up to the autopilot's echo."""
        end_ms = int(round((self.now_s + dt_s) * 1000))
        self.port.send(b"".join(frames) + self.ap.marker(end_ms))
        self._await(end_ms)

    def _await(self, end_ms: int) -> None:
        """Read the autopilot's answers until its SYSTEM_TIME of ``end_ms``."""
        deadline = time.monotonic() + self.reply_timeout_s
        while True:
            try:
                data = self.port.recv(max(0.0, deadline - time.monotonic()))
            except LinkTimeout as exc:
                raise BackendError(f"autopilot {self.sysid} did not answer at "
                                   f"t={end_ms / 1000:.1f} s within "
                                   f"{self.reply_timeout_s:.0f} s") from exc
            msgs = self.ap.feed(data, end_ms / 1000)
            if any(m.get_type() == "SYSTEM_TIME" and m.time_boot_ms == end_ms for m in msgs):
                self.now_s = end_ms / 1000
                return

    def close(self) -> None:
        """Close the serial port (the airframe process then ends)."""
        self.ap.close()
