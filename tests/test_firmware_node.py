"""One firmware node: GCS answers, params, telemetry rates, setpoints and the failsafe timeline."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from MAVProxy.modules.lib import param_ftp
from pymavlink import mavutil

from follower_firmware import telemetry
from follower_firmware.failsafe import Mode
from follower_firmware.link import LinkTimeout, MavCodec, mavlink, open_link
from follower_firmware.messages import (
    LEADER_COMPID,
    AirPacket,
    decode_state,
    encode_setpoint,
    encode_state,
    pack_air,
    setpoint_message,
    unpack_air,
)
from follower_firmware.node import FirmwareNode
from follower_firmware.params import PARAM_IDS, PARAM_ORDER, READ_ONLY, FirmwareParams, Home

STATE = np.array([200.0, -380.0, math.pi / 2, 0.1, 15.0, 0.02])


@pytest.fixture
def gcs() -> MavCodec:
    return MavCodec(255, mavlink.MAV_COMP_ID_MISSIONPLANNER)


def _ask(node: FirmwareNode, gcs: MavCodec, msg: mavlink.MAVLink_message,
         now_s: float = 0.0) -> list[mavlink.MAVLink_message]:
    node.receive_gcs(gcs.encode(msg), now_s)
    return gcs.parse(b"".join(node.flush(now_s).gcs))


def _types(msgs: list[mavlink.MAVLink_message]) -> list[str]:
    return [m.get_type() for m in msgs]


def _texts(msgs: list[mavlink.MAVLink_message]) -> list[str]:
    """The STATUSTEXTs among ``msgs``, chunks joined as a ground station joins them."""
    whole: list[str] = []
    chunks: dict[int, list[str]] = {}
    for m in msgs:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id == 0:
            whole.append(m.text)
            continue
        assert m.chunk_seq == len(chunks.setdefault(m.id, []))  # in order, none missing
        chunks[m.id].append(m.text)
        if len(m.text) < 50:
            whole.append("".join(chunks.pop(m.id)))
    assert not chunks, f"unfinished chunked STATUSTEXT {chunks}"
    return whole


def test_param_ids_are_unique_mavlink_names() -> None:
    assert len(set(PARAM_ORDER)) == len(PARAM_ORDER)
    assert all(len(pid) <= 16 and pid.isupper() for pid in PARAM_ORDER)
    assert set(PARAM_IDS) == set(FirmwareParams.__dataclass_fields__)


def test_param_list_read_and_set_takes_effect(gcs: MavCodec) -> None:
    node = FirmwareNode(3, FirmwareParams(), Home())
    listed = _ask(node, gcs, mavlink.MAVLink_param_request_list_message(3, 1))
    assert [m.param_id for m in listed] == list(PARAM_ORDER)
    assert {m.param_count for m in listed} == {len(PARAM_ORDER)}
    assert [m.param_index for m in listed] == list(range(len(PARAM_ORDER)))
    read = _ask(node, gcs, mavlink.MAVLink_param_request_read_message(3, 1, b"FS_SHORT_S", -1))
    assert _types(read) == ["PARAM_VALUE"] and read[0].param_value == pytest.approx(1.5)
    by_index = _ask(node, gcs, mavlink.MAVLink_param_request_read_message(
        3, 1, b"", PARAM_ORDER.index("D_COM_M")))
    assert by_index[0].param_id == "D_COM_M" and by_index[0].param_value == pytest.approx(30.0)
    set_ok = _ask(node, gcs, mavlink.MAVLink_param_set_message(
        3, 1, b"FS_SHORT_S", 0.75, mavlink.MAV_PARAM_TYPE_REAL32))
    assert set_ok[-1].param_value == pytest.approx(0.75) and node.params.fs_short_s == 0.75
    # An invalid value is refused, and the answer carries the value still in force.
    refused = _ask(node, gcs, mavlink.MAVLink_param_set_message(
        3, 1, b"FS_LONG_S", 0.1, mavlink.MAV_PARAM_TYPE_REAL32))
    assert _types(refused)[-1] == "PARAM_VALUE" and set(_types(refused)[:-1]) == {"STATUSTEXT"}
    assert _texts(refused) == ["PARAM_SET FS_LONG_S rejected: param fs_long_s (0.1) must "
                               "exceed fs_short_s (0.75): loiter follows wings-level"]
    assert refused[-1].param_value == pytest.approx(5.0) and node.params.fs_long_s == 5.0
    # A ground station's retries (MAVProxy sends a set three times) hear the reason once.
    again = _ask(node, gcs, mavlink.MAVLink_param_set_message(
        3, 1, b"FS_LONG_S", 0.1, mavlink.MAV_PARAM_TYPE_REAL32), now_s=1.0)
    assert _types(again) == ["PARAM_VALUE"]
    # The new short timeout governs the failsafe of a follower that lost its leader.
    node.receive_companion(encode_setpoint(3, 0.0, 0.0, STATE[5], node.params), 0.0)
    node.update(0.0, STATE)
    node.update(0.8, STATE)
    assert node.mode == Mode.FBWB


def test_mission_count_autopilot_version_and_command_ack(gcs: MavCodec) -> None:
    node = FirmwareNode(2, FirmwareParams(), Home())
    count = _ask(node, gcs, mavlink.MAVLink_mission_request_list_message(2, 1, 0))
    # ArduPilot's mission always holds home as item 0
    assert _types(count) == ["MISSION_COUNT"] and count[0].count == 1
    assert count[0].target_system == 255
    home = _ask(node, gcs, mavlink.MAVLink_mission_request_int_message(2, 1, 0, 0))
    assert _types(home) == ["MISSION_ITEM_INT"] and home[0].seq == 0
    assert home[0].command == mavlink.MAV_CMD_NAV_WAYPOINT
    assert home[0].frame == mavlink.MAV_FRAME_GLOBAL
    assert (home[0].x, home[0].y) == (round(Home().lat_deg * 1e7), round(Home().lon_deg * 1e7))
    assert home[0].z == pytest.approx(Home().alt_m)
    as_float = _ask(node, gcs, mavlink.MAVLink_mission_request_message(2, 1, 0, 0))
    assert _types(as_float) == ["MISSION_ITEM"]
    assert as_float[0].x == pytest.approx(Home().lat_deg)
    past = _ask(node, gcs, mavlink.MAVLink_mission_request_int_message(2, 1, 1, 0))
    assert _types(past) == ["MISSION_COUNT", "MISSION_ACK"]
    assert past[1].type == mavlink.MAV_MISSION_ERROR
    for kind in (mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
        empty = _ask(node, gcs, mavlink.MAVLink_mission_request_list_message(2, 1, kind))
        assert _types(empty) == ["MISSION_COUNT"] and empty[0].count == 0
        assert empty[0].mission_type == kind
    ver = _ask(node, gcs, mavlink.MAVLink_command_long_message(
        2, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
        mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
    assert _types(ver) == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    assert ver[0].result == mavlink.MAV_RESULT_ACCEPTED
    caps = ver[1].capabilities
    for answered in ("MAVLINK2", "PARAM_FLOAT", "MISSION_INT", "MISSION_FLOAT", "COMMAND_INT",
                     "MISSION_FENCE", "MISSION_RALLY", "SET_ATTITUDE_TARGET", "FTP"):
        assert caps & getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{answered}"), answered
    other = _ask(node, gcs, mavlink.MAVLink_command_long_message(
        2, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0))
    assert _types(other) == ["COMMAND_ACK"]
    assert other[0].command == mavlink.MAV_CMD_NAV_TAKEOFF
    assert other[0].result == mavlink.MAV_RESULT_UNSUPPORTED
    # Requests for another vehicle are not answered.
    assert _ask(node, gcs, mavlink.MAVLink_param_request_list_message(5, 1)) == []
    assert node.counters.dropped_wrong_sysid == 1


def test_heartbeat_and_telemetry_rates_on_simulation_time(gcs: MavCodec) -> None:
    node = FirmwareNode(4, FirmwareParams(), Home())
    counts: dict[str, int] = {}
    heartbeats = []
    for k in range(101):  # 10 s at 10 Hz, with setpoints every 0.5 s
        now_s = k * 0.1
        if k % 5 == 0:  # each a new decision (the same one again would be a duplicate)
            node.receive_companion(encode_setpoint(4, 0.0, 0.0, 0.0, node.params,
                                                   time_boot_ms=k * 100), now_s)
        if k % 10 == 0:  # a ground station's own heartbeat is normal traffic, not an error
            node.receive_gcs(gcs.encode(mavlink.MAVLink_heartbeat_message(
                mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)), now_s)
        for msg in gcs.parse(b"".join(node.update(now_s, STATE).gcs)):
            counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
            if msg.get_type() == "HEARTBEAT":
                heartbeats.append(msg)
    assert counts["HEARTBEAT"] == 11  # t = 0, 1, ..., 10
    assert counts["GLOBAL_POSITION_INT"] == counts["ATTITUDE"] == counts["VFR_HUD"] == 41
    assert counts["SYS_STATUS"] == counts["GPS_RAW_INT"] == counts["HOME_POSITION"] == 11
    assert counts["EXTENDED_SYS_STATE"] == 11
    assert "STATUSTEXT" not in counts
    assert node.counters.bad_packets == node.counters.packets_dropped == 0
    hb = heartbeats[0]
    assert hb.type == mavlink.MAV_TYPE_FIXED_WING
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == Mode.GUIDED and hb.get_srcSystem() == 4


def test_global_position_uses_documented_home() -> None:
    home = Home(lat_deg=47.0, lon_deg=8.0, alt_m=400.0)
    gcs = MavCodec(255, 190)
    node = FirmwareNode(2, FirmwareParams(), home)
    msgs = gcs.parse(b"".join(node.update(0.0, STATE).gcs))
    pos = next(m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT")
    x_m, y_m = home.to_local(pos.lat / 1e7, pos.lon / 1e7)
    assert x_m == pytest.approx(200.0, abs=0.02) and y_m == pytest.approx(-380.0, abs=0.02)
    assert pos.alt == 500_000 and pos.relative_alt == 100_000
    assert pos.hdg == 0 and pos.vx == 1500  # heading north at 15 m/s


def test_failsafe_timeline_level_loiter_and_rejoin(gcs: MavCodec) -> None:
    p = FirmwareParams()
    node = FirmwareNode(2, p, Home())
    node.receive_companion(encode_setpoint(2, 1.0, 0.2, STATE[5], p), 0.0)
    assert node.update(0.0, STATE).command == pytest.approx((1.0, 0.2), rel=1e-6)
    log: list[tuple[float, str]] = []
    modes = {}
    for k in range(1, 61):
        now_s = k * 0.1
        out = node.update(now_s, STATE)
        modes[round(now_s, 3)] = (node.mode, out.command)
        log += [(round(now_s, 3), m.text) for m in gcs.parse(b"".join(out.gcs))
                if m.get_type() == "STATUSTEXT"]
    assert modes[1.4][0] == Mode.GUIDED and modes[1.5][0] == Mode.FBWB
    assert modes[4.9][0] == Mode.FBWB and modes[5.0][0] == Mode.CIRCLE
    assert [t for t, _ in log] == [1.5, 5.0]
    assert "FBWB" in log[0][1] and "CIRCLE" in log[1][1]
    # Wings level: roll back toward 0 (STATE has phi = +0.1); loiter: bank toward +20 deg.
    assert modes[1.5][1][1] < 0
    assert modes[5.0][1][1] > 0
    node.receive_companion(encode_setpoint(2, -0.5, 0.1, STATE[5], p), 6.05)
    out = node.update(6.1, STATE)
    # it steers to its roll-rate target (w + 0.1 * 0.5) in the 0.45 s its period has left
    assert node.mode == Mode.GUIDED
    assert out.command == pytest.approx((-0.5, 0.05 / 0.45), rel=1e-6)
    texts = [m.text for m in gcs.parse(b"".join(out.gcs)) if m.get_type() == "STATUSTEXT"]
    assert texts and "GUIDED" in texts[0]
    assert node.counters.failsafe_events == 1  # one excursion out of GUIDED


def test_a_follower_that_never_heard_its_leader_stays_guided_wings_level(
        gcs: MavCodec) -> None:
    """No setpoint yet is no link lost (ArduPlane takes no GCS failsafe before a first
    contact): GUIDED for as long as it lasts, wings level at the speed held, as the env flies
    it; the first setpoint starts the timeline."""
    p = FirmwareParams()
    node = FirmwareNode(4, p, Home())
    level = (0.0, p.k_rate_hz * (-p.k_bank_hz * STATE[3] - STATE[5]))  # FBWB's roll law
    texts = []
    for k in range(121):  # 12 s, past fs_long_s
        out = node.update(k * 0.1, STATE)
        assert node.mode == Mode.GUIDED and out.command == pytest.approx(level), k
        texts += [m.text for m in gcs.parse(b"".join(out.gcs)) if m.get_type() == "STATUSTEXT"]
    assert texts == [] and node.counters.failsafe_events == 0
    node.receive_companion(encode_setpoint(4, 0.5, 0.1, STATE[5], p), 12.05)
    modes = {}
    for k in range(121, 181):
        node.update(k * 0.1, STATE)
        modes[k] = node.mode
    assert modes[134] == Mode.GUIDED and modes[136] == Mode.FBWB  # 1.5 s after 12.05 s
    assert modes[170] == Mode.FBWB and modes[171] == Mode.CIRCLE
    assert node.counters.failsafe_events == 1


def test_setpoint_encode_apply_round_trip_flies_the_sent_action() -> None:
    p = FirmwareParams()
    node = FirmwareNode(6, p, Home())
    a_v, alpha = 0.8123456789, -0.3217654321
    frame = encode_setpoint(6, a_v, alpha, STATE[5], p)
    msg = MavCodec(0, 0).parse(frame)[0]
    assert msg.target_system == 6 and msg.get_srcSystem() == 1
    assert msg.thrust == pytest.approx(0.5 + a_v / 3.0, rel=1e-6)
    assert msg.body_roll_rate == pytest.approx(STATE[5] + alpha * 0.5, rel=1e-6)
    node.receive_companion(frame, 0.0)
    cmd = node.update(0.0, STATE).command
    # a_v exactly as sent; alpha from steering to the float32 roll-rate target
    assert cmd[0] == float(np.float32(a_v))
    assert cmd[1] == pytest.approx(alpha, abs=1e-6)
    # After one decision step without a new setpoint the follower levels its wings at the
    # speed held: FBWB's roll law from phi = 0.1, w = 0.02.
    cmd_late = node.update(0.6, STATE).command
    assert cmd_late == pytest.approx((0.0, p.k_rate_hz * (-p.k_bank_hz * 0.1 - 0.02)))


def test_out_of_range_setpoints_clip_and_huge_or_nan_ones_are_rejected() -> None:
    p = FirmwareParams()
    node = FirmwareNode(2, p, Home())
    node.receive_companion(encode_setpoint(2, 3.0, -1.0, 0.0, p), 0.0)  # 2x the limits
    assert node.update(0.0, STATE).command == (p.a_v_max_mps2, -p.alpha_phi_max_radps2)
    for bad in (math.nan, math.inf, -math.inf, 1e6):
        node.receive_companion(encode_setpoint(2, bad, 0.0, 0.0, p), 0.1)
        node.receive_companion(encode_setpoint(2, 0.0, bad, 0.0, p), 0.1)
    assert node.counters.rejected_setpoints == 8
    # a speed target that is not a number, negative, or far beyond cruise: rejected too
    for bad in (math.nan, math.inf, -1.0, 1e6):
        node.receive_companion(encode_setpoint(2, 0.0, 0.0, 0.0, p, v_end_mps=bad), 0.1)
    assert node.counters.rejected_setpoints == 12
    assert node.update(0.1, STATE).command == (p.a_v_max_mps2, -p.alpha_phi_max_radps2)


def test_uplink_state_round_trip_and_hop_in_envelope() -> None:
    state = np.array([-123.456, 789.012, -2.9, -0.55, 22.5, -0.3])
    sysid, back, time_s = decode_state(encode_state(5, state, 12.5))
    assert sysid == 5 and time_s == 12.5
    np.testing.assert_allclose(back, state, rtol=1e-6, atol=1e-5)
    node = FirmwareNode(3, FirmwareParams(), Home())
    node.receive_air(pack_air(AirPacket(0, None, 0, encode_setpoint(5, 0, 0, 0,
                                                                    node.params))), 0, 0.0)
    pkt = node.update(0.0, state).air[0]
    assert unpack_air(pack_air(pkt)) == pkt
    assert pkt.next_hop == 0 and pkt.hop == 1 and pkt.src_node == 2
    sysid, back, _ = decode_state(pkt.payload)
    assert sysid == 3
    np.testing.assert_allclose(back, state, rtol=1e-6, atol=1e-5)


def test_setpoint_from_plain_roll_rate_and_thrust() -> None:
    p = FirmwareParams()
    node = FirmwareNode(2, p, Home())
    msg = setpoint_message(2, 0.0, 0.0, 0.0, p)
    msg.q = [1.0, 0.0, 0.0, 0.0]  # no exact form: fly thrust and roll rate
    msg.thrust, msg.body_roll_rate = 0.75, 0.2
    node.receive_gcs(MavCodec(1, LEADER_COMPID).encode(msg), 0.0)
    a_v, alpha = node.update(0.0, STATE).command
    assert a_v == pytest.approx(0.75)  # (0.75 - 0.5) * 2 * 1.5 m/s^2
    assert alpha == pytest.approx(0.5)  # 4/s * (0.2 - 0.02) = 0.72, clipped to 0.5 rad/s^2


def test_pymavlink_ground_station_over_udp_gets_params() -> None:
    """A stock mavutil GCS: it hears MAVLink 2 heartbeats, switches to v2, lists params."""
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)
    port = gcs.port.getsockname()[1]
    node = FirmwareNode(3, FirmwareParams(), Home())
    with open_link(f"udpout:127.0.0.1:{port}") as link:
        try:
            for frame in node.update(0.0, STATE).gcs:
                link.send(frame)
            hb = gcs.wait_heartbeat(timeout=5)
            assert hb is not None and hb.get_srcSystem() == 3
            gcs.target_system, gcs.target_component = 3, 1
            gcs.mav.param_request_list_send(3, 1)
            node.receive_gcs(link.recv(5.0), 0.1)
            for frame in node.flush(0.1).gcs:
                link.send(frame)
            names = set()
            while len(names) < len(PARAM_ORDER):
                msg = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
                assert msg is not None, f"only got {sorted(names)}"
                names.add(msg.param_id)
            assert names == set(PARAM_ORDER)
            assert node.counters.parse.mavlink1 == 0  # the GCS switched to MAVLink 2
            with pytest.raises(LinkTimeout):
                link.recv(0.01)
        finally:
            gcs.close()


def test_modes_are_named_by_pymavlink_as_arduplane_names_them() -> None:
    """What MAVProxy shows (pymavlink's table for an ArduPilot fixed wing) is the mode's name,
    and the number is ArduPlane's mode of the same behaviour."""
    for mode in Mode:
        hb = telemetry.heartbeat(mode)
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert mavutil.mode_string_v10(hb) == mode.name
        assert mavutil.mode_mapping_apm[int(mode)] == mode.name
    assert (Mode.GUIDED, Mode.FBWB, Mode.CIRCLE) == (15, 6, 1)


@pytest.mark.parametrize("length", [12, 50, 51, 100, 137])
def test_statustext_carries_any_length_whole(length: int) -> None:
    text = "".join(chr(ord("a") + k % 26) for k in range(length))
    msgs = telemetry.statustexts(text, mavlink.MAV_SEVERITY_WARNING, 7)
    frames = MavCodec(1, 1).parse(b"".join(MavCodec(2, 1).encode(m) for m in msgs))
    assert _texts(frames) == [text]
    assert all(len(m.text) <= 50 for m in frames)
    assert {m.id for m in frames} == ({0} if length <= 50 else {7})


def test_common_requests_are_answered(gcs: MavCodec) -> None:
    node = FirmwareNode(2, FirmwareParams(), Home(lat_deg=47.0, lon_deg=8.0, alt_m=400.0))
    node.update(0.0, STATE)
    node.flush(0.0)

    def command(cmd: int, *params: float) -> list[mavlink.MAVLink_message]:
        args = (list(params) + [0.0] * 7)[:7]
        return _ask(node, gcs, mavlink.MAVLink_command_long_message(2, 1, cmd, 0, *args), 0.1)

    home = command(mavlink.MAV_CMD_GET_HOME_POSITION)
    assert _types(home) == ["COMMAND_ACK", "HOME_POSITION"]
    assert home[0].result == mavlink.MAV_RESULT_ACCEPTED
    assert (home[1].latitude, home[1].longitude, home[1].altitude) == (470000000, 80000000,
                                                                       400000)
    for name in ("HEARTBEAT", "SYS_STATUS", "GPS_RAW_INT", "ATTITUDE", "GLOBAL_POSITION_INT",
                 "VFR_HUD", "HOME_POSITION", "EXTENDED_SYS_STATE", "AUTOPILOT_VERSION"):
        got = command(mavlink.MAV_CMD_REQUEST_MESSAGE, getattr(mavlink, f"MAVLINK_MSG_ID_{name}"))
        assert _types(got) == ["COMMAND_ACK", name]
        assert got[0].result == mavlink.MAV_RESULT_ACCEPTED
    state = command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
    assert state[1].landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
    unknown = command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS)
    assert _types(unknown) == ["COMMAND_ACK"]
    assert unknown[0].result == mavlink.MAV_RESULT_UNSUPPORTED
    sync = _ask(node, gcs, mavlink.MAVLink_timesync_message(tc1=0, ts1=123456789), 2.5)
    assert _types(sync) == ["TIMESYNC"] and (sync[0].tc1, sync[0].ts1) == (2_500_000_000,
                                                                          123456789)
    assert _ask(node, gcs, mavlink.MAVLink_timesync_message(tc1=5, ts1=1), 2.5) == []
    repo = command(mavlink.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, 47.1, 8.1, 500)
    acks = [m for m in repo if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1 and acks[0].result == mavlink.MAV_RESULT_DENIED
    assert _texts(repo) == ["refused DO_REPOSITION: the leader's setpoints steer this vehicle "
                            "in GUIDED; without them the failsafe timeline sets FBWB, then "
                            "CIRCLE"]


def test_set_message_interval_changes_the_stream(gcs: MavCodec) -> None:
    node = FirmwareNode(2, FirmwareParams(), Home())
    gpi = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT

    def interval(msgid: int, interval_us: float, cmd: int = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
                 ) -> list[mavlink.MAVLink_message]:
        return _ask(node, gcs, mavlink.MAVLink_command_long_message(
            2, 1, cmd, 0, msgid, interval_us, 0, 0, 0, 0, 0))

    def counted(seconds: float, start_s: float) -> dict[str, int]:
        counts: dict[str, int] = {}
        for k in range(round(seconds / 0.05)):
            for msg in gcs.parse(b"".join(node.update(start_s + k * 0.05, STATE).gcs)):
                counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
        return counts

    assert interval(gpi, 100_000)[0].result == mavlink.MAV_RESULT_ACCEPTED  # 10 Hz
    assert interval(mavlink.MAVLINK_MSG_ID_SYS_STATUS, -1)[0].result == \
        mavlink.MAV_RESULT_ACCEPTED  # stopped
    got = interval(gpi, 0, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL)
    assert _types(got) == ["COMMAND_ACK", "MESSAGE_INTERVAL"] and got[1].interval_us == 100_000
    counts = counted(2.0, 0.0)
    assert counts["GLOBAL_POSITION_INT"] == 20 and counts["ATTITUDE"] == 8  # 10 Hz and 4 Hz
    assert "SYS_STATUS" not in counts and counts["GPS_RAW_INT"] == 2
    assert interval(gpi, 0)[0].result == mavlink.MAV_RESULT_ACCEPTED  # back to TELEM_HZ
    assert counted(2.0, 2.0)["GLOBAL_POSITION_INT"] == 8
    for bad in (math.nan, -5.0):
        assert interval(gpi, bad)[0].result == mavlink.MAV_RESULT_DENIED
    # 100 Hz: faster than the firmware's 0.1 s update can send, so refused, not pretended
    assert interval(gpi, 10_000)[0].result == mavlink.MAV_RESULT_DENIED
    assert interval(gpi, 0, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL)[1].interval_us == 250_000
    assert interval(mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, 1e6)[0].result == \
        mavlink.MAV_RESULT_UNSUPPORTED


def _ftp(node: FirmwareNode, gcs: MavCodec, seq: int, session: int, opcode: int, size: int,
         offset: int = 0, data: bytes = b"") -> list[mavlink.MAVLink_message]:
    request = struct.pack("<HBBBBBBI", seq, session, opcode, size, 0, 0, 0, offset) + data
    return _ask(node, gcs, mavlink.MAVLink_file_transfer_protocol_message(
        0, 2, 0, list(request.ljust(251, b"\0"))))


def test_ftp_serves_the_param_file_as_mavproxy_reads_it_and_naks_the_rest(
        gcs: MavCodec) -> None:
    node = FirmwareNode(2, FirmwareParams(), Home())
    node.set_params(FirmwareParams(fs_short_s=0.75))
    path = b"@PARAM/param.pck?withdefaults=1"  # what MAVProxy asks for
    opened = _ftp(node, gcs, 7, 3, 4, len(path), data=path)
    assert _types(opened) == ["FILE_TRANSFER_PROTOCOL"]
    assert (opened[0].target_system, opened[0].target_component) == (
        255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
    reply = bytes(opened[0].payload)
    # seq + 1, the station's session, ACK (128), 4 bytes: the file's size
    assert list(reply[:6]) == [8, 0, 3, 128, 4, 4]
    size = struct.unpack_from("<I", reply, 12)[0]
    wrong = _ftp(node, gcs, 8, 5, 15, 239)  # another session: InvalidSession (4)
    assert bytes(wrong[0].payload)[3] == 129 and bytes(wrong[0].payload)[12] == 4
    burst = _ftp(node, gcs, 8, 3, 15, 239)  # BurstReadFile from offset 0
    assert burst and all(bytes(m.payload)[3] == 128 for m in burst)
    assert bytes(burst[-1].payload)[6] == 1  # the last packet completes the burst
    data = b"".join(bytes(m.payload)[12:12 + bytes(m.payload)[4]] for m in burst)
    assert len(data) == size
    decoded = param_ftp.ftp_param_decode(data)  # MAVProxy's own decoder
    assert decoded is not None
    got = {name.decode(): value for name, value, _ in decoded.params}
    assert list(got) == list(PARAM_ORDER)
    assert got == pytest.approx({pid: node.params.value_of(pid) for pid in PARAM_ORDER})
    assert got["FS_SHORT_S"] == pytest.approx(0.75)
    eof = _ftp(node, gcs, 9, 3, 15, 239, offset=size)
    assert list(bytes(eof[0].payload)[3:6]) == [129, 1, 15] and bytes(eof[0].payload)[12] == 6
    # any other file: FileNotFound (10) at once; a write: refused
    other = b"@SYS/threads.txt"
    nak = _ftp(node, gcs, 10, 0, 4, len(other), data=other)
    assert bytes(nak[0].payload)[3] == 129 and bytes(nak[0].payload)[12] == 10
    create = _ftp(node, gcs, 11, 0, 6, len(other), data=other)
    assert bytes(create[0].payload)[3] == 129
    upload = _ask(node, gcs, mavlink.MAVLink_mission_count_message(2, 1, 3, 0))
    assert _types(upload)[0] == "MISSION_ACK"
    assert upload[0].type == mavlink.MAV_MISSION_UNSUPPORTED and upload[0].target_system == 255
    assert _texts(upload) == ["refused mission upload: this firmware flies the leader's "
                              "setpoints and stores no mission"]
    fence = _ask(node, gcs, mavlink.MAVLink_mission_count_message(
        2, 1, 4, mavlink.MAV_MISSION_TYPE_FENCE), 1.0)
    assert _types(fence) == ["MISSION_ACK"]  # the same reason again is not repeated
    assert fence[0].mission_type == mavlink.MAV_MISSION_TYPE_FENCE
    clear = _ask(node, gcs, mavlink.MAVLink_mission_clear_all_message(2, 1, 0))
    assert _types(clear) == ["MISSION_ACK"] and clear[0].type == mavlink.MAV_MISSION_ACCEPTED


def test_read_only_params_refuse_writes_and_say_why(gcs: MavCodec) -> None:
    node = FirmwareNode(2, FirmwareParams(), Home())
    for pid, reason in READ_ONLY.items():
        before = node.params.value_of(pid)
        got = _ask(node, gcs, mavlink.MAVLink_param_set_message(
            2, 1, pid.encode(), before + 1.0, mavlink.MAV_PARAM_TYPE_REAL32))
        assert _texts(got) == [f"PARAM_SET {pid} rejected: {pid} is read-only: {reason}"]
        assert got[-1].param_value == pytest.approx(before)
        assert node.params.value_of(pid) == before
    writable = set(PARAM_ORDER) - set(READ_ONLY)
    assert len(writable) == len(PARAM_ORDER) - 3


def test_ardupilot_telemetry_local_position_time_battery_and_honest_rates(
        gcs: MavCodec) -> None:
    node = FirmwareNode(3, FirmwareParams(), Home())
    got: list[mavlink.MAVLink_message] = []
    for k in range(21):  # 2 s at the 0.1 s update step
        got += gcs.parse(b"".join(node.update(k * 0.1, STATE).gcs))
    by_type = {m.get_type(): m for m in got}
    local, glob = by_type["LOCAL_POSITION_NED"], by_type["GLOBAL_POSITION_INT"]
    assert (local.x, local.y) == pytest.approx((STATE[1], STATE[0]))  # north, east of home
    assert local.z == pytest.approx(-glob.relative_alt / 1000)
    assert local.vx == pytest.approx(glob.vx / 100, abs=0.01)
    assert "SYSTEM_TIME" in by_type and by_type["SYSTEM_TIME"].time_boot_ms == 2000
    status = by_type["SYS_STATUS"]
    assert status.voltage_battery != 65535 and 10500 <= status.voltage_battery <= 12600
    assert 0 <= status.battery_remaining <= 100
    for bit in ("SENSOR_3D_MAG", "AHRS", "SENSOR_BATTERY", "PREARM_CHECK"):
        flag = getattr(mavlink, f"MAV_SYS_STATUS_{bit}")
        assert status.onboard_control_sensors_present & flag
        assert status.onboard_control_sensors_health & flag
    # TELEM_HZ above what the 0.1 s update can send is refused with its range...
    refused = _ask(node, gcs, mavlink.MAVLink_param_set_message(
        3, 1, b"TELEM_HZ", 100.0, mavlink.MAV_PARAM_TYPE_REAL32), now_s=2.0)
    assert _texts(refused) == ["PARAM_SET TELEM_HZ rejected: param telem_hz must be at most "
                               "10 Hz (the firmware runs every 0.1 s), got 100"]
    assert node.params.telem_hz == 4.0
    # ...and the highest accepted rate is the rate sent
    _ask(node, gcs, mavlink.MAVLink_param_set_message(
        3, 1, b"TELEM_HZ", 10.0, mavlink.MAV_PARAM_TYPE_REAL32), now_s=2.0)
    sent = []
    for k in range(21, 46):  # the 4 Hz schedule's pending slot, then 2 s at the new rate
        frames = gcs.parse(b"".join(node.update(k * 0.1, STATE).gcs))
        sent += frames if k >= 26 else []
    assert sum(m.get_type() == "ATTITUDE" for m in sent) == 20


def test_stream_rate_parameters_change_the_measured_rate_and_refuse_what_they_cannot(
        gcs: MavCodec) -> None:
    """SR0_* set their stream group's rate as ArduPlane groups them; an SR0 value the
    firmware could not keep is refused with the value in force; SET_MESSAGE_INTERVAL still
    overrides one message."""
    node = FirmwareNode(3, FirmwareParams(), Home())

    def measure(start_s: float) -> dict[str, int]:
        counts: dict[str, int] = {}
        for k in range(100):  # 10 s at the firmware's 10 Hz update
            for msg in gcs.parse(b"".join(node.update(start_s + k * 0.1, STATE).gcs)):
                counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
        return counts

    def set_param(pid: str, value: float, now_s: float) -> float:
        got = _ask(node, gcs, mavlink.MAVLink_param_set_message(
            3, 1, pid.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32), now_s)
        return next(m.param_value for m in got if m.get_type() == "PARAM_VALUE")

    before = measure(0.0)
    assert before["GLOBAL_POSITION_INT"] == before["LOCAL_POSITION_NED"] == 40  # TELEM_HZ 4
    assert before["ATTITUDE"] == 40 and before["SYSTEM_TIME"] == 10  # STATUS_HZ 1
    assert set_param("SR0_POSITION", 2.0, 10.0) == 2.0
    assert set_param("SR0_EXTRA3", 5.0, 10.0) == 5.0
    after = measure(10.0)
    assert after["GLOBAL_POSITION_INT"] == after["LOCAL_POSITION_NED"] == 20
    assert after["ATTITUDE"] == 40 and after["VFR_HUD"] == 40  # EXTRA1, EXTRA2 unchanged
    assert after["SYSTEM_TIME"] == after["EKF_STATUS_REPORT"] == 50
    assert after["SYS_STATUS"] == 10  # EXT_STAT unchanged
    # faster than the firmware's update, or not a rate: refused, the old value answered
    assert set_param("SR0_POSITION", 50.0, 20.0) == 2.0
    assert set_param("SR0_EXTRA1", -3.0, 20.0) == -1.0
    assert set_param("SR0_EXTRA1", 0.0, 20.0) == 0.0  # 0 stops the stream
    ack = _ask(node, gcs, mavlink.MAVLink_command_long_message(
        3, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
        mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e6, 0, 0, 0, 0, 0), 20.0)
    assert ack[0].result == mavlink.MAV_RESULT_ACCEPTED
    last = measure(20.0)
    assert "ATTITUDE" not in last
    assert last["GLOBAL_POSITION_INT"] == 10 and last["LOCAL_POSITION_NED"] == 20
