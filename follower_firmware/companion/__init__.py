"""The follower firmware on a companion computer (``swarm follower``), free of the SITL.

* :mod:`.config`: what a companion is told (sysid, autopilot, links, home, keys, clock), a
  frozen dataclass read from TOML and flags.
* :mod:`.autopilot_port`: the autopilot's port (serial, UDP or TCP) with its adapter, the
  telemetry estimate and the signed codec.
* :mod:`.radio`: the radio link between companions (UDP on a mesh, or a serial telemetry
  radio) carrying the firmware's air packets.
* :mod:`.clock`: the signing clock, from the autopilot's GPS time, else TIMESYNC with the
  leader.
* :mod:`.runtime`: the loop that ties them to a :class:`~follower_firmware.node.FirmwareNode`.
"""
