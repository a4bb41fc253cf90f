"""The ground-station router's routing: the target read from a frame's bytes is the target
pymavlink decodes, and a TCP stream is cut into whole frames."""

from __future__ import annotations

from follower_firmware.link import MavCodec, mavlink
from swarm_sitl.processes.gcs_router import _TARGET_AT, split_frames, targets_of


def test_every_targeted_message_routes_as_pymavlink_reads_its_target() -> None:
    codec = MavCodec(255, 190)
    assert len(_TARGET_AT) > 50  # the dialect's messages with a target_system
    samples = [
        mavlink.MAVLink_param_set_message(3, 1, b"TELEM_HZ", 5.0, 9),
        mavlink.MAVLink_param_request_read_message(6, 1, b"", 2),
        mavlink.MAVLink_command_long_message(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_command_int_message(5, 1, 0, 176, 0, 0, 0, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_mission_request_int_message(4, 1, 0, 0),
        mavlink.MAVLink_file_transfer_protocol_message(0, 1, 0, [0] * 251),
        mavlink.MAVLink_set_attitude_target_message(0, 6, 1, 134, [1, 0, 0, 0], 0, 0, 0, 0.5),
    ]
    for msg in samples:
        frame = codec.encode(msg)
        decoded = codec.parse(frame)[0]
        assert targets_of(frame, 6) == {decoded.target_system - 1}, msg.get_type()
    # no target, target 0, garbage: every vehicle; another system: none
    assert targets_of(codec.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)), 6) \
        == set(range(6))
    assert targets_of(codec.encode(mavlink.MAVLink_param_request_list_message(0, 0)), 6) \
        == set(range(6))
    assert targets_of(b"\x00garbage", 6) == set(range(6))
    assert targets_of(codec.encode(mavlink.MAVLink_param_request_list_message(9, 1)), 6) == set()
    two = codec.encode(mavlink.MAVLink_param_request_list_message(2, 1)) + codec.encode(
        mavlink.MAVLink_param_request_list_message(5, 1))
    assert targets_of(two, 6) == {1, 4}


def test_a_stream_is_cut_into_whole_frames_and_the_garbage_between() -> None:
    codec = MavCodec(255, 190)
    a = codec.encode(mavlink.MAVLink_param_request_list_message(2, 1))
    b = codec.encode(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    buf = bytearray(a + b"junk" + b[:5])
    assert split_frames(buf) == [a, b"junk"]
    assert bytes(buf) == b[:5]  # the start of a frame still arriving
    buf += b[5:]
    assert split_frames(buf) == [b] and not buf
