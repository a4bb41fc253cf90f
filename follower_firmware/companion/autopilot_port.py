"""The companion's end of its autopilot's port: adapter, telemetry estimate, signed codec.

One class for every host: ``swarm follower`` on a companion computer and the SITL's
vehicle process in autopilot mode write the adapter's messages through it, as
``(sysid, 191)``, and fold what the autopilot answers into the adapter and the estimate.
The port itself is a :class:`~follower_firmware.transport.Link` (``serial:``, ``tcp:``, or a
UDP link with a fixed peer); byte streams are cut into frames by
:class:`~follower_firmware.framing.FrameStream`.

Signing: :meth:`AutopilotPort.setup_signing` sends ``SETUP_SIGNING`` with the UAV's link key
(the wired port is the secure link MAVLink's signing guide asks for that message), stamped
with the signing clock; from then on the codec signs every frame and takes signed ones only.

After each step's setpoints the port sends ``SYSTEM_TIME`` with ``time_unix_usec = 0`` (no
time offered) and ``time_boot_ms`` = the companion's time. ArduPilot hands the UNIX time to
its RTC (``GCS_Common.cpp`` ``handle_system_time_message``), which refuses any time before
2022 (``libraries/AP_RTC/AP_RTC.cpp`` ``set_utc_usec``), so 0 sets nothing; what PX4 does
with it has not been checked. The SITL's simulated autopilot flies to that time and echoes
it (``swarm_sitl.processes.airframe``), which is how it keeps step with the companion.
"""

from __future__ import annotations

from follower_firmware.autopilot.base import AUTOPILOT_COMPID, COMPANION_COMPID, Adapter
from follower_firmware.autopilot.estimate import TelemetryEstimate
from follower_firmware.framing import FrameStream
from follower_firmware.link import Link, MavCodec, Signing, mavlink
from follower_firmware.signing import stamp_now

COMPANION_LINK_ID = 5
"""the signing link id of the companion's frames to its autopilot"""


class AutopilotPort:
    """A companion's autopilot port (see the module doc); no loop of its own."""

    def __init__(self, link: Link, adapter: Adapter, estimate: TelemetryEstimate,
                 signing_key: bytes | None) -> None:
        self.link = link
        self.adapter = adapter
        self.estimate = estimate
        self.sysid = adapter.sysid
        self.key = signing_key
        self.codec = MavCodec(self.sysid, COMPANION_COMPID, signing=None if signing_key is None
                              else Signing(signing_key, COMPANION_LINK_ID))
        self.stream = FrameStream()
        self.foreign = 0
        """frames from another system or component than this UAV's autopilot (ignored)"""

    def setup_signing(self) -> None:
        """Hand the autopilot the link key (once, first on the port); nothing unsigned."""
        if self.key is None:
            return
        self.link.send(self.codec.encode(mavlink.MAVLink_setup_signing_message(
            target_system=self.sysid, target_component=AUTOPILOT_COMPID,
            secret_key=list(self.key), initial_timestamp=stamp_now())))

    def marker(self, now_ms: int) -> bytes:
        """The companion's ``SYSTEM_TIME`` at ``now_ms`` (module doc), encoded."""
        return self.codec.encode(mavlink.MAVLink_system_time_message(0, now_ms))

    def step(self, now_s: float, command: tuple[float, float],
             marker_ms: int | None = None) -> None:
        """The adapter's messages for ``command`` now, then the time marker (at ``marker_ms``,
        default now), in one write."""
        msgs = self.adapter.step(now_s, command, self.estimate.state, self.estimate.air_data)
        ms = int(round(now_s * 1000)) if marker_ms is None else marker_ms
        self.link.send(b"".join(self.codec.encode(m) for m in msgs) + self.marker(ms))

    def feed(self, data: bytes, now_s: float) -> list[mavlink.MAVLink_message]:
        """Fold bytes read from the port into the adapter and the estimate; the autopilot's
        messages among them (frames from anyone else on the port are counted and dropped)."""
        out: list[mavlink.MAVLink_message] = []
        for frame in self.stream.feed(data):
            for msg in self.codec.parse(frame):
                if (msg.get_srcSystem(), msg.get_srcComponent()) != (self.sysid,
                                                                      AUTOPILOT_COMPID):
                    self.foreign += 1
                    continue
                self.adapter.receive(msg, now_s)
                self.estimate.update(msg)
                out.append(msg)
        return out

    def close(self) -> None:
        """Close the port."""
        self.link.close()
