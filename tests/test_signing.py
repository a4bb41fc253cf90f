"""MAVLink 2 signing: the key file, and what a signed firmware node refuses, counted by kind."""

from __future__ import annotations

import math
import secrets
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v10 import common as mavlink1

from follower_firmware.keys import (
    KeyFileError,
    key_id,
    load_or_create_key,
    load_replay,
    persist_replay,
    read_key,
    replay_path,
)
from follower_firmware.link import (
    AIR_LINK,
    COMPANION_LINK,
    GCS_LINK,
    MavCodec,
    Signing,
    mavlink,
)
from follower_firmware.messages import (
    LEADER_COMPID,
    AirPacket,
    pack_air,
    setpoint_message,
)
from follower_firmware.node import FirmwareNode
from follower_firmware.params import FirmwareParams, Home
from leader_brain.cli import main

KEY = secrets.token_bytes(32)
STATE = np.array([200.0, -380.0, math.pi / 2, 0.1, 15.0, 0.02])
N = 25


def _node(sysid: int = 3) -> FirmwareNode:
    return FirmwareNode(sysid, FirmwareParams(), Home(), Signing(KEY, AIR_LINK))


def _leader(key: bytes = KEY) -> MavCodec:
    return MavCodec(1, LEADER_COMPID, signing=Signing(key, COMPANION_LINK))


def _setpoint(target: int, a_v: float = 1.0, time_ms: int = 0) -> mavlink.MAVLink_message:
    return setpoint_message(target, a_v, 0.0, 0.0, FirmwareParams(), time_boot_ms=time_ms)


def _air(frame: bytes) -> bytes:
    return pack_air(AirPacket(0, 2, 0, frame))


# ------------------------------------------------------------------ the key file
def test_key_file_is_created_private_and_its_id_is_not_the_key(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture
                                                               ) -> None:
    path = tmp_path / "sub" / "swarm.key"
    key = load_or_create_key(path)
    assert len(key) == 32 and path.stat().st_mode & 0o777 == 0o600
    assert load_or_create_key(path) == key == read_key(path)
    passphrase = path.read_text().strip()
    assert main(["key", "show-id", "--key-file", str(path)]) == 0
    out = capsys.readouterr().out
    assert key_id(key) in out and passphrase not in out and key.hex() not in out
    assert main(["key", "new", "--key-file", str(path)]) == 2  # never overwrites
    assert main(["key", "rotate", "--key-file", str(path)]) == 0
    out = capsys.readouterr().out
    assert passphrase not in out and read_key(path) != key
    assert read_key(path.with_name("swarm.key.prev")) == key
    assert path.with_name("swarm.key.prev").stat().st_mode & 0o777 == 0o600


def test_a_key_file_others_can_read_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "swarm.key"
    load_or_create_key(path)
    path.chmod(0o644)
    with pytest.raises(KeyFileError, match="readable by others"):
        read_key(path)


# ------------------------------------------------------------------ refused frames
def test_signed_setpoint_from_the_leader_is_flown() -> None:
    node = _node()
    node.receive_air(_air(_leader().encode(_setpoint(3))), 0, 0.0)
    assert node.counters.setpoints_applied == 1
    assert node.update(0.0, STATE).command[0] == pytest.approx(1.0)


def _attacks(target: int) -> dict[str, list[bytes]]:
    """N command frames of each kind an outsider can make (setpoints, a PARAM_SET)."""
    leader = _leader()
    # distinct decisions (one decision heard twice is a duplicate, not flown again)
    recorded = [leader.encode(_setpoint(target, time_ms=k + 1)) for k in range(N)]
    wrong = _leader(secrets.token_bytes(32))
    unsigned = MavCodec(1, LEADER_COMPID)
    v1 = mavlink1.MAVLink(None, srcSystem=1, srcComponent=LEADER_COMPID)
    v1_set = mavlink1.MAVLink_param_set_message(target, 1, b"FS_SHORT_S", 0.05, 9)
    return {
        "replayed": recorded,
        "bad_signature": [wrong.encode(_setpoint(target)) for _ in range(N)],
        "unsigned": [unsigned.encode(_setpoint(target)) for _ in range(N)],
        "mavlink1": [bytes(v1_set.pack(v1)) for _ in range(N)],
    }


@pytest.mark.parametrize("path", ["air", "companion"])
def test_replayed_wrong_key_unsigned_and_mavlink1_frames_are_all_refused(path: str) -> None:
    target = 3 if path == "air" else 1  # the companion link is the leader's own vehicle's
    node = _node(target)
    attacks = _attacks(target)
    for frame in attacks["replayed"]:  # the originals, once: flown
        _feed(node, path, frame)
    applied = node.counters.setpoints_applied
    assert applied == N
    for kind, frames in attacks.items():
        for frame in frames:
            _feed(node, path, frame)
        assert getattr(node.counters.parse, kind) == N, kind
    assert node.counters.setpoints_applied == applied
    assert node.params == FirmwareParams()


def _feed(node: FirmwareNode, path: str, frame: bytes) -> None:
    if path == "air":
        node.receive_air(_air(frame), 0, 0.0)
    else:
        node.receive_companion(frame, 0.0)


def test_unsigned_param_set_is_refused_with_a_reason_and_reads_back_unchanged() -> None:
    node = _node()
    gcs = MavCodec(255, 190)
    for pid, value in (("FS_SHORT_S", 0.05), ("FS_LONG_S", 0.1), ("TELEM_HZ", 0.0),
                       ("UPLINK_PERIOD_S", 30.0)):
        before = node.params
        node.receive_gcs(gcs.encode(mavlink.MAVLink_param_set_message(
            3, 1, pid.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)), 0.0)
        text = [m.text for m in gcs.parse(b"".join(node.flush(0.0).gcs))
                if m.get_type() == "STATUSTEXT"]
        assert text == [f"refused PARAM_SET {pid}: unsigned"]
        node.receive_gcs(gcs.encode(mavlink.MAVLink_param_request_read_message(
            3, 1, pid.encode(), -1)), 0.0)  # a read: answered although unsigned
        back = [m for m in gcs.parse(b"".join(node.flush(0.0).gcs))
                if m.get_type() == "PARAM_VALUE"]
        assert len(back) == 1 and back[0].param_value == pytest.approx(before.value_of(pid))
        assert node.params == before
    assert node.counters.refused_unsigned == 4


def test_badly_signed_frames_are_refused_even_where_unsigned_ones_may_read() -> None:
    node = _node()
    wrong = MavCodec(255, 190, signing=Signing(secrets.token_bytes(32), GCS_LINK))
    node.receive_gcs(wrong.encode(mavlink.MAVLink_param_request_list_message(3, 1)), 0.0)
    assert node.counters.parse.bad_signature == 1 and node.flush(0.0).gcs == []


def test_signed_param_set_takes_effect() -> None:
    node = _node()
    gcs = MavCodec(255, 190, signing=Signing(KEY, GCS_LINK))
    node.receive_gcs(gcs.encode(mavlink.MAVLink_param_set_message(
        3, 1, b"FS_SHORT_S", 2.0, mavlink.MAV_PARAM_TYPE_REAL32)), 0.0)
    back = [m for m in gcs.parse(b"".join(node.flush(0.0).gcs)) if m.get_type() == "PARAM_VALUE"]
    assert back[0].param_value == pytest.approx(2.0) and node.params.fs_short_s == 2.0


def test_unsigned_commands_that_change_state_are_refused() -> None:
    node = _node()
    gcs = MavCodec(255, 190)
    arm = mavlink.MAVLink_command_long_message(3, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                               0, 0, 0, 0, 0, 0, 0)
    ask = mavlink.MAVLink_command_long_message(3, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                               mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                               0, 0, 0, 0, 0, 0)
    mode = mavlink.MAVLink_set_mode_message(3, 1, 0)
    for msg in (arm, mode, _setpoint(3), ask):
        node.receive_gcs(gcs.encode(msg), 0.0)
    msgs = gcs.parse(b"".join(node.flush(0.0).gcs))
    assert "AUTOPILOT_VERSION" in [m.get_type() for m in msgs]
    # each reason whole (the first in two chunks), each refused command acked as denied
    assert "".join(m.text for m in msgs if m.get_type() == "STATUSTEXT") == (
        "refused COMMAND_LONG COMPONENT_ARM_DISARM: unsigned" "refused SET_MODE: unsigned"
        "refused SET_ATTITUDE_TARGET: unsigned")
    assert [(m.command, m.result) for m in msgs if m.get_type() == "COMMAND_ACK"] == [
        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_RESULT_DENIED),
        (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_RESULT_ACCEPTED)]
    assert node.counters.refused_unsigned == 3 and node.counters.setpoints_applied == 0


def test_setpoints_only_from_the_leaders_ids() -> None:
    node = _node()
    other = MavCodec(1, 1, signing=Signing(KEY, AIR_LINK))  # right key, wrong component
    node.receive_air(_air(other.encode(_setpoint(3))), 0, 0.0)
    node.receive_air(_air(other.encode(_setpoint(5))), 0, 0.0)  # not relayed either
    assert node.counters.refused_source == 2 and node.counters.setpoints_applied == 0
    assert node.flush(0.0).air == []


def test_a_forged_future_timestamp_does_not_lock_the_leader_out() -> None:
    node = _node()
    leader = _leader()
    forged = bytearray(leader.encode(_setpoint(3, 0.5)))
    forged[-12:-6] = (2**48 - 1).to_bytes(6, "little")  # signature no longer matches
    node.receive_air(_air(bytes(forged)), 0, 0.0)
    node.receive_air(_air(leader.encode(_setpoint(3))), 0, 0.0)
    assert node.counters.parse.bad_signature == 1 and node.counters.setpoints_applied == 1


def test_replay_state_survives_a_restart(tmp_path: Path) -> None:
    key_path = tmp_path / "swarm.key"
    key = load_or_create_key(key_path)
    leader = MavCodec(1, LEADER_COMPID, signing=Signing(key, COMPANION_LINK))
    frames = [leader.encode(_setpoint(3)) for _ in range(3)]
    node = FirmwareNode(3, FirmwareParams(), Home(), Signing(key, AIR_LINK))
    for frame in frames:
        node.receive_air(_air(frame), 0, 0.0)
    persist_replay(key_path, "vehicle3", node.replay_state())
    assert replay_path(key_path, "vehicle3").stat().st_mode & 0o777 == 0o600
    sent, streams = load_replay(replay_path(key_path, "vehicle3"))
    again = FirmwareNode(3, FirmwareParams(), Home(), Signing(key, AIR_LINK, sent, streams))
    for frame in frames:  # recorded before the restart
        again.receive_air(_air(frame), 0, 0.0)
    assert again.counters.parse.replayed == 3 and again.counters.setpoints_applied == 0
    again.receive_air(_air(leader.encode(_setpoint(3))), 0, 0.0)
    assert again.counters.setpoints_applied == 1


def test_a_stock_pymavlink_ground_station_with_the_passphrase_can_write(tmp_path: Path) -> None:
    """What MAVProxy's ``signing key PASSPHRASE`` does: mavutil signing with SHA-256 of it."""
    import hashlib

    from pymavlink import mavutil

    from follower_firmware.link import open_link

    key_path = tmp_path / "swarm.key"
    key = load_or_create_key(key_path)
    gcs = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255)
    port = gcs.port.getsockname()[1]
    node = FirmwareNode(3, FirmwareParams(), Home(), Signing(key, AIR_LINK))
    with open_link(f"udpout:127.0.0.1:{port}") as link:
        try:
            for frame in node.update(0.0, STATE).gcs:
                link.send(frame)
            assert gcs.wait_heartbeat(timeout=5) is not None
            # after the first heartbeat, as in MAVProxy (mavutil has switched to MAVLink 2)
            gcs.setup_signing(hashlib.sha256(key_path.read_bytes().strip()).digest(),
                              sign_outgoing=True)
            gcs.mav.param_set_send(3, 1, b"FS_SHORT_S", 2.5, mavlink.MAV_PARAM_TYPE_REAL32)
            node.receive_gcs(link.recv(5.0), 0.1)
        finally:
            gcs.close()
    assert node.params.fs_short_s == 2.5, node.counters.summary()


def _stream_rates(node: FirmwareNode, gcs: MavCodec, seconds: float) -> dict[str, int]:
    """How many of each streamed message the node sends a ground station in ``seconds``."""
    counts: dict[str, int] = {}
    for k in range(round(seconds * 100)):
        for msg in gcs.parse(b"".join(node.update(k / 100, STATE).gcs)):
            counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1
    return counts


def test_unsigned_request_data_stream_is_refused_and_a_signed_one_sets_the_rate() -> None:
    request = mavlink.MAVLink_request_data_stream_message(3, 1, mavlink.MAV_DATA_STREAM_EXTRA1,
                                                          20, 1)
    default = _stream_rates(_node(), MavCodec(255, 190), 2.0)
    node, plain = _node(), MavCodec(255, 190)
    node.receive_gcs(plain.encode(request), 0.0)
    said = [m.text for m in plain.parse(b"".join(node.flush(0.0).gcs))]
    assert said == ["refused REQUEST_DATA_STREAM: unsigned"]
    assert node.counters.refused_unsigned == 1
    assert _stream_rates(node, plain, 2.0) == default  # still the default telemetry
    node, signed = _node(), MavCodec(255, 190, signing=Signing(KEY, GCS_LINK))
    node.receive_gcs(signed.encode(request), 0.0)
    assert node.flush(0.0).gcs == []  # REQUEST_DATA_STREAM has no answer
    rates = _stream_rates(node, signed, 2.0)
    assert rates["ATTITUDE"] == 40 != default["ATTITUDE"]
    assert {k: v for k, v in rates.items() if k != "ATTITUDE"} == {
        k: v for k, v in default.items() if k != "ATTITUDE"}
