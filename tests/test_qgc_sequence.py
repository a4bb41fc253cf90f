"""The firmware driven through QGroundControl's own download sequences (QGroundControl itself
is not run here: there is no binary on the development machine).

What QGroundControl does, read from its source:

* Plans (``src/MissionManager/PlanManager.cc``, timeouts in ``PlanManager.h``): one
  ``PlanManager`` per ``mission_type`` (mission, fence, rally). ``loadFromVehicle`` sends
  ``MISSION_REQUEST_LIST`` to component ``MAV_COMP_ID_AUTOPILOT1`` with the plan's type and
  waits ``_ackTimeoutMilliseconds`` (1500) for ``MISSION_COUNT``, retrying the list up to
  ``_maxRetryCount`` (5) times. A ``MISSION_COUNT`` of another type is dropped (a stale
  answer). Count 0 ends the read at once: it sends ``MISSION_ACK`` ``MAV_MISSION_ACCEPTED`` of
  the type. Otherwise it asks item by item with ``MISSION_REQUEST_INT`` (the next index still
  to read), each with the shorter ``_retryTimeoutMilliseconds`` (250) and the same retries;
  it takes only ``MISSION_ITEM_INT`` (``_mavlinkMessageReceived`` has no case for
  ``MISSION_ITEM``), drops one of another type, and ends with ``MISSION_ACK`` accepted. A
  ``MISSION_ACK`` error while it waits fails the read (ArduPilot's spurious
  ``MAV_MISSION_INVALID_SEQUENCE`` excepted).
* Parameters (``src/FactSystem/ParameterManager.cc``): ``refreshAllParameters`` sends
  ``PARAM_REQUEST_LIST`` to ``MAV_COMP_ID_ALL`` and re-sends it if nothing came in 6 s
  (``_initialRequestTimeoutTimer``). The first ``PARAM_VALUE`` of a component puts every
  index below its ``param_count`` on a wait list; each ``PARAM_VALUE`` takes its index off;
  when 1 s passes without one it was waiting for (``_waitingParamTimeoutTimer``), it asks for
  up to 11 missing indices with ``PARAM_REQUEST_READ`` by index (empty name). Its parameter
  cache and ``_HASH_CHECK`` are for PX4 only; ArduPilot's parameters are read every time.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from follower_firmware.link import MavCodec, mavlink
from follower_firmware.node import FirmwareNode
from follower_firmware.params import PARAM_ORDER, FirmwareParams, Home

STATE = np.array([200.0, -380.0, math.pi / 2, 0.0, 15.0, 0.0])
ACK_TIMEOUT_S, RETRY_TIMEOUT_S, MAX_RETRIES = 1.5, 0.25, 5
"""PlanManager.h's _ackTimeoutMilliseconds, _retryTimeoutMilliseconds, _maxRetryCount"""
SYSID = 2


class Qgc:
    """A ground station that speaks to one firmware node as QGroundControl does, on the
    node's simulation clock (a timeout is time passed without the awaited answer)."""

    def __init__(self, node: FirmwareNode) -> None:
        self.node = node
        self.codec = MavCodec(255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
        self.now_s = 1.0
        self.retries = 0
        self.log: list[str] = []

    def exchange(self, msg: mavlink.MAVLink_message) -> list[mavlink.MAVLink_message]:
        """Send ``msg``; what the node answers. Only the answers: its periodic telemetry
        (which carries the parameter list with every heartbeat) would hide a missing one."""
        self.node.receive_gcs(self.codec.encode(msg), self.now_s)
        out = self.codec.parse(b"".join(self.node.flush(self.now_s).gcs))
        self.log.append(f"{self.now_s:5.2f} > {msg.get_type()}: "
                        + ", ".join(m.get_type() for m in out
                                    if m.get_type().startswith(("MISSION", "PARAM", "STATUS"))))
        return out

    def await_answer(self, msg: mavlink.MAVLink_message, kind: str, timeout_s: float,
                     accept: Callable[[mavlink.MAVLink_message], bool]
                     ) -> mavlink.MAVLink_message:
        """Send ``msg`` until an answer of ``kind`` that ``accept`` takes comes, retrying as
        PlanManager does; a MISSION_ACK error on the way fails the read, as there."""
        for attempt in range(MAX_RETRIES + 1):
            for answer in self.exchange(msg):
                if answer.get_type() == "MISSION_ACK" and answer.type not in (
                        mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_INVALID_SEQUENCE):
                    pytest.fail(f"{msg.get_type()}: the vehicle answered MISSION_ACK "
                                f"{answer.type}: QGroundControl fails the read")
                if answer.get_type() == kind and accept(answer):
                    return answer
            self.retries += attempt < MAX_RETRIES
            self.now_s += timeout_s
        pytest.fail(f"{msg.get_type()}: no {kind} after {MAX_RETRIES} retries")

    def load_plan(self, mission_type: int) -> list[mavlink.MAVLink_message]:
        """PlanManager::loadFromVehicle for one plan type: the items read."""
        count = self.await_answer(
            mavlink.MAVLink_mission_request_list_message(SYSID, mavlink.MAV_COMP_ID_AUTOPILOT1,
                                                         mission_type),
            "MISSION_COUNT", ACK_TIMEOUT_S, lambda m: m.mission_type == mission_type).count
        items = []
        for seq in range(count):
            items.append(self.await_answer(
                mavlink.MAVLink_mission_request_int_message(
                    SYSID, mavlink.MAV_COMP_ID_AUTOPILOT1, seq, mission_type),
                "MISSION_ITEM_INT", RETRY_TIMEOUT_S,
                lambda m, seq=seq: m.mission_type == mission_type and m.seq == seq))
        after = self.exchange(mavlink.MAVLink_mission_ack_message(
            SYSID, mavlink.MAV_COMP_ID_AUTOPILOT1, mavlink.MAV_MISSION_ACCEPTED, mission_type))
        # the read is over: the vehicle says nothing more about it
        assert not [m for m in after if m.get_type().startswith("MISSION")], after
        return items

    def load_parameters(self) -> dict[str, mavlink.MAVLink_message]:
        """ParameterManager::refreshAllParameters, then its 1 s wait-and-re-request loop."""
        got: dict[int, mavlink.MAVLink_message] = {}
        waiting: set[int] | None = None
        answers = self.exchange(mavlink.MAVLink_param_request_list_message(
            SYSID, mavlink.MAV_COMP_ID_ALL))
        for _ in range(MAX_RETRIES + 1):
            for m in answers:
                if m.get_type() != "PARAM_VALUE" or m.get_srcComponent() != 1:
                    continue
                if waiting is None:
                    waiting = set(range(m.param_count))
                waiting.discard(m.param_index)
                got[m.param_index] = m
            if waiting is not None and not waiting:
                return {m.param_id: m for m in got.values()}
            self.now_s += 1.0
            self.retries += 1
            answers = [a for index in sorted(waiting or ())[:11] for a in self.exchange(
                mavlink.MAVLink_param_request_read_message(SYSID, 1, b"", index))]
        pytest.fail(f"parameters still missing: {sorted(waiting or ())}")


@pytest.fixture
def qgc() -> Qgc:
    node = FirmwareNode(SYSID, FirmwareParams(), Home())
    node.update(0.0, STATE)  # booted: a state to report
    node.flush(0.0)
    return Qgc(node)


def test_qgc_reads_mission_fence_and_rally_as_its_plan_manager_does(qgc: Qgc) -> None:
    mission = qgc.load_plan(mavlink.MAV_MISSION_TYPE_MISSION)
    fence = qgc.load_plan(mavlink.MAV_MISSION_TYPE_FENCE)
    rally = qgc.load_plan(mavlink.MAV_MISSION_TYPE_RALLY)
    print("\n" + "\n".join(qgc.log))
    # ArduPilot's mission: home at seq 0, which QGroundControl's ArduPilot plugin shows as
    # the plan's home; no fence and no rally points
    assert [(m.seq, m.command) for m in mission] == [(0, mavlink.MAV_CMD_NAV_WAYPOINT)]
    home = Home()
    assert (mission[0].x, mission[0].y) == (round(home.lat_deg * 1e7), round(home.lon_deg * 1e7))
    # a global frame, so QGroundControl scales x, y by 1e-7 (only MAV_FRAME_MISSION is not)
    assert mission[0].frame in (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
    assert mission[0].z == pytest.approx(home.alt_m)
    assert fence == [] and rally == []
    assert qgc.retries == 0  # every answer within the first try


def test_qgc_reads_a_stale_answer_of_another_plan_type_as_it_does(qgc: Qgc) -> None:
    """QGroundControl's three plan managers share the link: an answer carries its
    mission_type, so a fence read never takes a mission's count."""
    answers = qgc.exchange(mavlink.MAVLink_mission_request_list_message(
        SYSID, mavlink.MAV_COMP_ID_AUTOPILOT1, mavlink.MAV_MISSION_TYPE_FENCE))
    counts = [m for m in answers if m.get_type() == "MISSION_COUNT"]
    assert [(m.mission_type, m.count) for m in counts] == [(mavlink.MAV_MISSION_TYPE_FENCE, 0)]
    assert counts[0].target_system == 255
    assert counts[0].target_component == mavlink.MAV_COMP_ID_MISSIONPLANNER


def test_qgc_reads_every_parameter_as_its_parameter_manager_does(qgc: Qgc) -> None:
    params = qgc.load_parameters()
    assert sorted(params) == sorted(PARAM_ORDER)
    assert {m.param_count for m in params.values()} == {len(PARAM_ORDER)}
    assert {m.param_type for m in params.values()} == {mavlink.MAV_PARAM_TYPE_REAL32}
    assert "_HASH_CHECK" not in params  # QGroundControl's cache is PX4's, not ArduPilot's
    assert qgc.retries == 0


def test_qgc_fills_the_parameters_it_missed_by_index(qgc: Qgc) -> None:
    """A lossy link: QGroundControl re-requests the indices it lacks, one PARAM_REQUEST_READ
    each with an empty name, and the firmware answers them by index."""
    missed = [3, 11, len(PARAM_ORDER) - 1]
    for index in missed:
        got = qgc.exchange(mavlink.MAVLink_param_request_read_message(SYSID, 1, b"", index))
        values = [m for m in got if m.get_type() == "PARAM_VALUE"]
        assert [(m.param_index, m.param_id) for m in values] == [(index, PARAM_ORDER[index])]
