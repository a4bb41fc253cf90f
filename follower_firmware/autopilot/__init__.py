"""Autopilot adapters: the firmware's command, turned into what each autopilot accepts.

On the aircraft the follower firmware runs on the companion computer, as component 191
(``MAV_COMP_ID_ONBOARD_COMPUTER``) of its UAV's system, and talks MAVLink to the autopilot
over a serial port. The firmware decides ``(a_v_mps2, alpha_phi_radps2)`` (the kinematic
model's action, :mod:`follower_firmware.setpoint`); an adapter turns it into messages:

* ``native``: none. The firmware drives the vehicle directly (the SITL vehicle process).
* ``arduplane``: GUIDED mode, ``SET_ATTITUDE_TARGET`` with a roll-angle quaternion and
  thrust, re-sent every 0.1 s (ArduPlane holds each for 3 s), speed through
  ``MAV_CMD_GUIDED_CHANGE_SPEED`` (:mod:`.arduplane`).
* ``px4``: offboard, ``SET_ATTITUDE_TARGET`` with body rates and thrust streamed at 10 Hz
  from before the mode switch (:mod:`.px4`).

Adapters do no I/O: :meth:`Adapter.step` returns messages, the host encodes them (as
``(sysid, 191)``, signed) and writes them to the autopilot's port; what the autopilot sends
goes to :meth:`Adapter.receive`. The vehicle's state as the companion knows it comes from the
autopilot's telemetry (:class:`~follower_firmware.autopilot.estimate.TelemetryEstimate`).
"""

from __future__ import annotations

from follower_firmware.autopilot.base import Adapter, AdapterConfig
from follower_firmware.autopilot.native import NativeAdapter
from follower_firmware.params import FirmwareParams

AUTOPILOTS = ("native", "arduplane", "px4")


def make_adapter(name: str, sysid: int, params: FirmwareParams,
                 cfg: AdapterConfig | None = None) -> Adapter:
    """The adapter called ``name`` for UAV ``sysid`` (ValueError if unknown)."""
    cfg = cfg if cfg is not None else AdapterConfig()
    if name == "native":
        return NativeAdapter(sysid, params, cfg)
    if name == "arduplane":
        from follower_firmware.autopilot.arduplane import ArduPlaneAdapter
        return ArduPlaneAdapter(sysid, params, cfg)
    if name == "px4":
        from follower_firmware.autopilot.px4 import Px4Adapter
        return Px4Adapter(sysid, params, cfg)
    raise ValueError(f"autopilot must be one of {AUTOPILOTS}, got {name!r}")


__all__ = ["AUTOPILOTS", "Adapter", "AdapterConfig", "make_adapter"]
