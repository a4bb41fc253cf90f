"""Mission, fence and rally downloads as ArduPlane answers them.

What a ground station that trusts the ArduPilot identity relies on (ArduPilot's
``libraries/GCS_MAVLink/MissionItemProtocol.cpp`` and ``MissionItemProtocol_Waypoints.cpp``):

* The mission always holds home as item 0 (``AP_Mission`` keeps it there), so
  ``MISSION_COUNT`` of a mission is at least 1; this firmware stores nothing else, so it is
  exactly 1. Fence and rally lists are empty (count 0), which ends their download at once.
* ``MISSION_REQUEST_INT`` is answered with ``MISSION_ITEM_INT``; the older ``MISSION_REQUEST``
  with ``MISSION_ITEM`` (ArduPilot converts the int item to floats). Home is a
  ``MAV_CMD_NAV_WAYPOINT`` in ``MAV_FRAME_GLOBAL`` (altitude above mean sea level), current 0,
  autocontinue 1, as ``AP_Mission::mission_cmd_to_mavlink_int`` writes it.
* A mission item past the end is answered, as ArduPilot does, with the mission's true
  ``MISSION_COUNT`` (to put the station right) and ``MISSION_ACK`` ``MAV_MISSION_ERROR``; a fence
  or rally item (there are none) with ``MAV_MISSION_INVALID_SEQUENCE``.
* The station's closing ``MISSION_ACK`` needs no answer.

QGroundControl downloads as its ``src/MissionManager/PlanManager.cc`` says:
``MISSION_REQUEST_LIST``, then ``MISSION_REQUEST_INT`` for each item to component 1, a count of
0 ending the transaction at once, and item 0 of an ArduPilot mission taken as home. dronekit
asks with ``MISSION_REQUEST`` and MAVSDK with ``MISSION_REQUEST_INT`` (``mission_raw``).

Uploads are refused elsewhere (:func:`follower_firmware.gcs.mission_write_ack`), at once and
with the reason: the follower flies the leader's setpoints and stores no mission.
"""

from __future__ import annotations

from follower_firmware.link import mavlink
from follower_firmware.params import Home

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
DOWNLOADS = (MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY)
"""the mission types a station may download (MAV_MISSION_TYPE_ALL is for clearing)"""


def item_count(mission_type: int) -> int:
    """Items a download of ``mission_type`` holds: home alone in the mission, none else."""
    return 1 if mission_type == MISSION else 0


def mission_count(request: mavlink.MAVLink_message, src: tuple[int, int]
                  ) -> mavlink.MAVLink_message:
    """The answer to MISSION_REQUEST_LIST from ``src`` (sysid, compid)."""
    kind = request.mission_type
    if kind not in DOWNLOADS:
        return mavlink.MAVLink_mission_ack_message(
            target_system=src[0], target_component=src[1],
            type=mavlink.MAV_MISSION_UNSUPPORTED, mission_type=kind)
    return mavlink.MAVLink_mission_count_message(
        target_system=src[0], target_component=src[1], count=item_count(kind),
        mission_type=kind)


def home_item(home: Home, src: tuple[int, int], as_int: bool) -> mavlink.MAVLink_message:
    """Item 0 of the mission: home, as MISSION_ITEM_INT (``as_int``) or MISSION_ITEM."""
    common = {"target_system": src[0], "target_component": src[1], "seq": 0,
              "frame": mavlink.MAV_FRAME_GLOBAL, "command": mavlink.MAV_CMD_NAV_WAYPOINT,
              "current": 0, "autocontinue": 1, "param1": 0.0, "param2": 0.0, "param3": 0.0,
              "param4": 0.0, "z": float(home.alt_m), "mission_type": MISSION}
    if as_int:
        return mavlink.MAVLink_mission_item_int_message(
            x=round(home.lat_deg * 1e7), y=round(home.lon_deg * 1e7), **common)
    return mavlink.MAVLink_mission_item_message(x=home.lat_deg, y=home.lon_deg, **common)


def mission_item(request: mavlink.MAVLink_message, src: tuple[int, int], home: Home
                 ) -> list[mavlink.MAVLink_message]:
    """The answer to MISSION_REQUEST / MISSION_REQUEST_INT from ``src``."""
    kind = request.mission_type
    if kind == MISSION and request.seq == 0:
        return [home_item(home, src, request.get_type() == "MISSION_REQUEST_INT")]
    nack = mavlink.MAV_MISSION_ERROR if kind == MISSION else mavlink.MAV_MISSION_INVALID_SEQUENCE
    ack = mavlink.MAVLink_mission_ack_message(
        target_system=src[0], target_component=src[1], type=nack, mission_type=kind)
    if kind == MISSION:  # ArduPilot tells the station the true size first
        return [mavlink.MAVLink_mission_count_message(
            target_system=src[0], target_component=src[1], count=item_count(kind),
            mission_type=kind), ack]
    return [ack]
