"""Replay state that survives any end of a run, and signing clocks no key holder can move.

A vehicle process is killed with SIGKILL after flying recorded setpoints; the next process
of the same role must refuse every one of them (here through the ground-station port, which
also takes unsigned frames), and still fly the leader's new ones.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from follower_firmware import signing
from follower_firmware.keys import ReplayStore, load_or_create_key, persist_replay, signing_for
from follower_firmware.link import (
    AIR_LINK,
    COMPANION_LINK,
    FUTURE_LIMIT_S,
    GCS_LINK,
    STAMP_UNITS_PER_S,
    MavCodec,
    Signing,
    mavlink,
)
from follower_firmware.messages import LEADER_COMPID, setpoint_message
from follower_firmware.node import FirmwareNode
from follower_firmware.params import FirmwareParams, Home

STATE = np.array([200.0, -380.0, math.pi / 2, 0.1, 15.0, 0.02])
DAY_S = 86400.0

_CHILD = """
import sys, time
from pathlib import Path
from follower_firmware.keys import signing_for
from follower_firmware.link import AIR_LINK
from follower_firmware.node import FirmwareNode
from follower_firmware.params import FirmwareParams, Home
node = FirmwareNode(3, FirmwareParams(), Home(), signing_for(Path(sys.argv[1]), "vehicle3",
                                                             AIR_LINK))
for frame in Path(sys.argv[2]).read_bytes().split(b"--cut--"):
    node.receive_gcs(frame, 0.0)
print(node.counters.setpoints_applied, flush=True)
time.sleep(600)  # killed here: no clean exit, no replay state saved at exit
"""


def _now_stamp() -> int:
    return int((time.time() - 1420070400) * STAMP_UNITS_PER_S)


def _leader(key: bytes, ahead_s: float = 0.0) -> MavCodec:
    return MavCodec(1, LEADER_COMPID, signing=Signing(
        key, COMPANION_LINK, sent_stamp=_now_stamp() + int(ahead_s * STAMP_UNITS_PER_S)))


def _setpoints(codec: MavCodec, n: int, first_ms: int) -> list[bytes]:
    return [codec.encode(setpoint_message(3, 1.0, 0.0, 0.0, FirmwareParams(),
                                          time_boot_ms=first_ms + 500 * k)) for k in range(n)]


def test_setpoints_flown_before_a_kill_9_are_refused_after_it(tmp_path: Path) -> None:
    key_path = tmp_path / "swarm.key"
    key = load_or_create_key(key_path)
    # an earlier run that ended cleanly left its (old) state behind
    early_signing = signing_for(key_path, "vehicle3", AIR_LINK)
    early = FirmwareNode(3, FirmwareParams(), Home(), early_signing)
    early.receive_gcs(_setpoints(_leader(key), 1, 100)[0], 0.0)
    persist_replay(key_path, "vehicle3", early.replay_state())
    assert isinstance(early_signing.store, ReplayStore)
    early_signing.store.release()
    # the run that is killed: stamped a few seconds ahead, so that only the state the dead
    # process wrote (not the next start's floor) can refuse the replay
    recorded = _setpoints(_leader(key, ahead_s=FUTURE_LIMIT_S / 2), 112, 50_000)
    frames = tmp_path / "frames.bin"
    frames.write_bytes(b"--cut--".join(recorded))
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(key_path), str(frames)],
                             stdout=subprocess.PIPE, text=True, env=dict(os.environ))
    try:
        assert child.stdout is not None
        assert child.stdout.readline().strip() == "112"  # it flew every one
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(30)
    after = FirmwareNode(3, FirmwareParams(), Home(), signing_for(key_path, "vehicle3",
                                                                  AIR_LINK))
    for frame in recorded:  # the replay, with no key, through the ground-station port
        after.receive_gcs(frame, 0.0)
    assert after.counters.setpoints_applied == 0, after.counters.summary()
    assert after.counters.parse.replayed == 112
    leader = _leader(key, ahead_s=FUTURE_LIMIT_S / 2 + 1.0)  # the next run's real leader
    after.receive_gcs(_setpoints(leader, 1, 500)[0], 0.0)
    assert after.counters.setpoints_applied == 1


def test_a_key_holder_a_day_ahead_moves_no_clock(tmp_path: Path) -> None:
    key = load_or_create_key(tmp_path / "swarm.key")
    node = FirmwareNode(3, FirmwareParams(), Home(), Signing(key, AIR_LINK))
    ahead = MavCodec(255, 190, signing=Signing(
        key, GCS_LINK, sent_stamp=_now_stamp() + int(DAY_S * STAMP_UNITS_PER_S)))
    node.receive_gcs(ahead.encode(mavlink.MAVLink_param_set_message(
        3, 1, b"FS_SHORT_S", 2.0, mavlink.MAV_PARAM_TYPE_REAL32)), 0.0)
    assert node.params.fs_short_s == FirmwareParams().fs_short_s
    assert node.counters.parse.future_stamp == 1
    sent, _ = node.replay_state()
    assert sent < _now_stamp() + int(FUTURE_LIMIT_S * STAMP_UNITS_PER_S)
    # a correct ground station (its own clock) and the leader are still heard
    gcs = MavCodec(254, 190, signing=Signing(key, GCS_LINK))
    node.receive_gcs(gcs.encode(mavlink.MAVLink_param_set_message(
        3, 1, b"FS_SHORT_S", 2.5, mavlink.MAV_PARAM_TYPE_REAL32)), 0.0)
    assert node.params.fs_short_s == 2.5
    node.receive_gcs(_setpoints(_leader(key), 1, 500)[0], 0.0)
    assert node.counters.setpoints_applied == 1
    # and what the node signs stays on this machine's clock for the next receiver
    rx = MavCodec(1, LEADER_COMPID, signing=Signing(key, COMPANION_LINK))
    assert rx.parse(b"".join(node.update(0.0, STATE).gcs))
    assert rx.stats.future_stamp == 0


def test_a_receiver_refuses_frames_recorded_before_it_started(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """No replay state at all (deleted, or never written): anything older than the start's
    floor is refused, where pymavlink takes any new stream up to a minute old."""
    key = load_or_create_key(tmp_path / "swarm.key")
    then = _now_stamp() - 30 * STAMP_UNITS_PER_S
    with monkeypatch.context() as m:  # recorded 30 s ago, on a clock that said so
        m.setattr(signing, "stamp_now", lambda: then)
        recorded = _setpoints(_leader(key, ahead_s=-30.0), 3, 1000)
    node = FirmwareNode(3, FirmwareParams(), Home(), Signing(key, AIR_LINK))
    for frame in recorded:
        node.receive_gcs(frame, 0.0)
    assert node.counters.setpoints_applied == 0 and node.counters.parse.replayed == 3
