"""The ``native`` adapter: no autopilot; the host applies the firmware's command itself."""

from __future__ import annotations

from follower_firmware.autopilot.base import Adapter


class NativeAdapter(Adapter):
    """The SITL vehicle flown directly by the firmware (no messages)."""

    name = "native"

    @property
    def drives_directly(self) -> bool:
        """Always: the command goes straight to the vehicle model."""
        return True
