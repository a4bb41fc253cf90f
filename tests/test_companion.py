"""``swarm follower`` as a process: the follower firmware on a companion computer, its
autopilot (the SITL's ArduPlane personality) on a pty, its radio UDP on 127.0.0.1, its
signing clock set from GPS time or TIMESYNC even when its system clock is minutes off."""

from __future__ import annotations

import math
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from follower_firmware.companion.config import CompanionConfigError, build, read_toml
from follower_firmware.companion.radio import PacketStream, open_radio
from follower_firmware.keys import load_or_create_set, signing_for
from follower_firmware.link import AIR_LINK, LinkError, MavCodec, mavlink
from follower_firmware.messages import (
    LEADER_COMPID,
    AirPacket,
    pack_air,
    setpoint_message,
    state_from_message,
    unpack_air,
)
from follower_firmware.params import FirmwareParams, Home
from follower_firmware.swarm import wrap_angle
from swarm_sitl.model.config import Scenario, scenario_to_dict
from swarm_sitl.model.scenario import episode_to_dict, sitl_episode
from swarm_sitl.processes.airframe import Airframe, pty_path_file
from swarm_sitl.processes.run_config import RunConfig, new_token

SKEW_S = 300.0
"""the follower's system clock is five minutes fast"""
HOME = Home()
# Runs the CLI with time.time() SKEW seconds off: a companion whose clock was never set.
SKEWED = ("import sys, time; _t = time.time; _s = float(sys.argv.pop(1)); "
          "time.time = lambda: _t() + _s; from leader_brain.cli import main; "
          "sys.exit(main(sys.argv[1:]))")
WAIT_S = 40.0
"""wall seconds for a companion to start and be heard (generous: a loaded 2-core machine)"""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


AirframeFactory = Callable[[Scenario, Path, int, bool], tuple[Airframe, str]]


@pytest.fixture
def airframe() -> Iterator[AirframeFactory]:
    """Makes the ArduPlane personality on the kinematic airframe, serving its pty in a
    thread; at teardown each port is released and its thread must end (a companion that
    died without a word would otherwise leave it waiting, to raise in a later test)."""
    made: list[tuple[Airframe, threading.Thread]] = []

    def make(sc: Scenario, log_dir: Path, sysid: int, gps_time: bool) -> tuple[Airframe, str]:
        log_dir.mkdir()
        cfg = RunConfig(
            scenario=scenario_to_dict(sc), seed=0, episode=episode_to_dict(sitl_episode(sc, 0)),
            clock="lockstep", speedup=1.0, duration_s=30.0, radio_port=1,
            vehicle_ports=(2,) * 6, companion_port=3, leader_port=4,
            gcs_url="udpout:127.0.0.1:9", log_dir=str(log_dir),
            summary_path=str(log_dir / "summary.json"), autopilot="arduplane",
            token=new_token())
        af = Airframe(cfg, sysid - 1)
        af.gps_time = gps_time
        # its EKF origin 250 m from home: only the GPS mapping puts it where it is
        af.personality.origin_offset_m = (250.0, -80.0)
        thread = threading.Thread(target=af.serve, daemon=True)
        thread.start()
        made.append((af, thread))
        return af, pty_path_file(log_dir, sysid).read_text().strip()

    yield make
    for af, thread in made:
        af.release_port()
        thread.join(timeout=10)
        assert not thread.is_alive(), f"airframe {af.sysid} still serving its port"


def follower(sysid: int, pty: str, radio_port: int, peer_port: int, key: Path | None,
             skew_s: float, *extra: str) -> subprocess.Popen[str]:
    """``swarm follower`` in a process whose clock is ``skew_s`` off."""
    home = f"{HOME.lat_deg},{HOME.lon_deg},{HOME.alt_m}"
    keys = ["--key-file", str(key)] if key is not None else ["--unsigned"]
    cmd = [sys.executable, "-c", SKEWED, str(skew_s), "follower", "--sysid", str(sysid),
           "--autopilot", "arduplane", "--autopilot-link", f"serial:{pty}:921600",
           "--radio", f"udp:127.0.0.1:{radio_port}", "--radio-peer", f"127.0.0.1:{peer_port}",
           f"--home={home}", *keys, "--clock-timeout-s", "20", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


def stop(proc: subprocess.Popen[str]) -> str:
    proc.terminate()
    out, _ = proc.communicate(timeout=20)
    return out


@pytest.fixture
def key_set(tmp_path) -> Path:
    path = tmp_path / "keys" / "swarm.key"
    path.parent.mkdir(mode=0o700)
    load_or_create_set(path)
    return path


@pytest.fixture
def leader_radio() -> Iterator[tuple[socket.socket, int]]:
    """The test's socket playing the leader's radio (node 0)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.5)
        yield sock, int(sock.getsockname()[1])


def odometry_heard(sock: socket.socket, codec: MavCodec, sysid: int, wait_s: float
                   ) -> tuple[list[mavlink.MAVLink_message], int]:
    """The ODOMETRY frames from ``sysid`` that pass ``codec``'s checks within ``wait_s``,
    and the datagrams heard."""
    got: list[mavlink.MAVLink_message] = []
    heard = 0
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline and len(got) < 3:
        try:
            data = sock.recv(4096)
        except TimeoutError:
            continue
        heard += 1
        pkt = unpack_air(data)
        got += [m for m in codec.parse(pkt.payload)
                if m.get_type() == "ODOMETRY" and m.get_srcSystem() == sysid]
    return got, heard


def test_follower_with_a_clock_5_min_fast_signs_on_gps_time(keep, tmp_path, key_set,
                                                             leader_radio, airframe) -> None:
    """GPS time from the autopilot puts the companion's signing clock right: the leader
    (its key, its clock) accepts its ODOMETRY, which places it by GPS from the shared home
    (the autopilot's EKF origin is elsewhere). The same companion trusting its own clock
    flies nothing."""
    sock, port = leader_radio
    af, pty = airframe(keep, tmp_path / "ap", 3, gps_time=True)
    leader = MavCodec(1, LEADER_COMPID, signing=signing_for(key_set, "leader", AIR_LINK))
    proc = follower(3, pty, free_udp_port(), port, key_set, SKEW_S)
    try:
        got, heard = odometry_heard(sock, leader, 3, WAIT_S)
    finally:
        out = stop(proc)
    assert "signing clock from GPS time" in out, out
    offset = float(out.split("(offset ")[1].split(" s)")[0])
    assert offset == pytest.approx(-SKEW_S, abs=0.5)
    assert got, f"no ODOMETRY of sysid 3 passed the leader's checks ({heard} heard): {out}"
    _, state, _ = state_from_message(got[-1])
    truth = af.model.truth
    # it moved for at most a step or two since (15 m/s); heading, bank and speed agree
    assert math.hypot(state[0] - truth[0], state[1] - truth[1]) < 5.0
    assert abs(wrap_angle(state[2] - truth[2])) < 0.05
    assert state[3:5] == pytest.approx(truth[3:5], abs=0.05)
    assert leader.stats.future_stamp == 0

    af2, pty2 = airframe(keep, tmp_path / "ap2", 3, gps_time=True)
    leader2 = MavCodec(1, LEADER_COMPID, signing=signing_for(key_set, "leader", AIR_LINK))
    proc = follower(3, pty2, free_udp_port(), port, key_set, SKEW_S, "--clock", "system")
    try:
        got, heard = odometry_heard(sock, leader2, 3, 8.0)
    finally:
        out = stop(proc)
    # Five minutes off, even its own autopilot refuses its frames once keyed (stamped in
    # the future), so it never flies, and nothing of it passes the leader either.
    assert not got and leader2.stats.frames_ok == 0, out
    assert "autopilot mode None" in out and af2.codec.stats.future_stamp > 0, out


def test_follower_without_gps_time_syncs_its_clock_with_the_leaders_companion(
        keep, tmp_path, key_set, airframe) -> None:
    """No GPS time: TIMESYNC with the leader's companion (system 1) sets the follower's
    clock; its uplink then reaches swarm fly's side through the leader's firmware and passes
    the leader's signature checks, and a setpoint from swarm fly reaches its autopilot."""
    pa, pb = free_udp_port(), free_udp_port()
    fly = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fly.bind(("127.0.0.1", 0))
    fly.settimeout(0.5)
    _, pty1 = airframe(keep, tmp_path / "ap1", 1, gps_time=False)
    af3, pty3 = airframe(keep, tmp_path / "ap3", 3, gps_time=False)
    lead = follower(1, pty1, pa, pb, key_set, 0.0, "--clock", "system", "--leader-link",
                    f"udpout:127.0.0.1:{fly.getsockname()[1]}")
    foll = follower(3, pty3, pb, pa, key_set, SKEW_S, "--clock", "timesync")
    leader = MavCodec(1, LEADER_COMPID, signing=signing_for(key_set, "leader", 2))
    heard3 = []
    try:
        deadline = time.monotonic() + WAIT_S
        peer = None
        while time.monotonic() < deadline and len(heard3) < 5:
            try:
                data, peer = fly.recvfrom(4096)
            except TimeoutError:
                continue
            heard3 += [m for m in leader.parse(data)
                       if m.get_type() == "ODOMETRY" and m.get_srcSystem() == 3]
        assert heard3, "no ODOMETRY of sysid 3 reached swarm fly's side signed and in time"
        assert peer is not None
        roll0 = af3.model.truth[3]
        for k in range(30):  # 3 s of a hard roll command for sysid 3, as swarm fly sends
            fly.sendto(leader.encode(setpoint_message(3, 0.0, 0.6, 0.0, FirmwareParams(),
                                                      1000 + 100 * k),
                                     to=3), peer)
            time.sleep(0.1)
        rolled = abs(af3.model.truth[3] - roll0)
    finally:
        out3 = stop(foll)
        out1 = stop(lead)
        fly.close()
    assert "signing clock from TIMESYNC with the leader" in out3, out3
    offset = float(out3.split("(offset ")[1].split(" s)")[0])
    assert offset == pytest.approx(-SKEW_S, abs=0.5)
    assert "timesync answered" in out1 and "timesync answered 0" not in out1, out1
    assert rolled > math.radians(5), (out1, out3)


def test_timesync_fails_in_one_line_without_a_leader(keep, tmp_path, key_set, airframe
                                                     ) -> None:
    _, pty = airframe(keep, tmp_path / "ap", 4, gps_time=False)
    proc = follower(4, pty, free_udp_port(), free_udp_port(), key_set, 0.0, "--clock",
                    "timesync", "--clock-timeout-s", "2")
    out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 1, out
    assert "swarm follower: error: no TIMESYNC answer from the leader within 2 s" in out, out


def test_serial_radio_packets_are_cut_from_a_stream() -> None:
    """A telemetry radio delivers bytes in any pieces, with noise between packets."""
    frames = [pack_air(AirPacket(2, None, 1, MavCodec(3, 1).encode(
        mavlink.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)))) for _ in range(3)]
    data = b"\x00SA" + frames[0] + b"junk" + frames[1] + frames[2]
    stream = PacketStream()
    got = [p for i in range(0, len(data), 7) for p in stream.feed(data[i:i + 7])]
    assert got == frames and stream.skipped == 2


def test_serial_radio_over_a_pty(keep, tmp_path) -> None:
    """The serial radio link as `swarm follower` opens it, over a pseudo-terminal."""
    master, slave = os.openpty()
    radio = open_radio(f"serial:{os.ttyname(slave)}:57600")
    try:
        pkt = pack_air(AirPacket(0, 2, 0, MavCodec(1, 191).encode(
            mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3))))
        os.write(master, pkt[:5])
        assert radio.recv(1.0) == []  # half a packet: nothing yet
        os.write(master, pkt[5:])
        assert radio.recv(1.0) == [pkt]
        radio.send(pkt)
        assert os.read(master, 4096) == pkt
    finally:
        radio.close()
        os.close(master)
        os.close(slave)


RADIO = {"link": "udp:h:1", "peers": ["h:2"]}


@pytest.mark.parametrize(("table", "says"), [
    ({"sysid": 0}, "sysid must be 1..6"),
    ({"sysid": 2, "autopilot": "inav"}, "autopilot must be one of arduplane, px4, got 'inav'"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "COM3"}, "autopilot_link 'COM3'"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "tcp:a:1", "radio": {"link": "x"}},
     "radio link 'x'"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "tcp:a:1",
      "radio": {"link": "udp:h:1"}}, "a udp radio needs its peers or one broadcast address"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "tcp:a:1",
      "radio": {"link": "serial:/dev/x:57600", "peers": ["h:1"]}}, "are for a udp: radio"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "tcp:a:1",
      "radio": {"link": "udp:h:1", "peers": ["h:1"]}, "home": {"lat_deg": 1.0}},
     "the swarm's home is needed"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "tcp:a:1",
      "radio": RADIO, "home": {"lat_deg": 91.0, "lon_deg": 0, "alt_m": 0},
      "unsigned": True}, "home lat_deg must be within"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "tcp:a:1",
      "radio": RADIO, "home": {"lat_deg": 1, "lon_deg": 0, "alt_m": 0}},
     "a key file is needed"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "tcp:a:1", "unsigned": True,
      "radio": RADIO, "home": {"lat_deg": 1, "lon_deg": 0, "alt_m": 0},
      "firmware": {"fs_short_s": -1}}, "param fs_short_s must be > 0"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "tcp:a:1", "unsigned": True,
      "radio": RADIO, "home": {"lat_deg": 1, "lon_deg": 0, "alt_m": 0},
      "adapter": {"roll_tc": 1}}, "[adapter]: unknown key 'roll_tc'"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "tcp:a:1", "unsigned": True,
      "radio": RADIO, "home": {"lat_deg": 1, "lon_deg": 0, "alt_m": 0},
      "leader_link": "udpout:127.0.0.1:1"}, "is for the leader's companion, sysid 1"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "tcp:a:1", "unsigned": True,
      "radio": RADIO, "home": {"lat_deg": 1, "lon_deg": 0, "alt_m": 0},
      "clock": {"source": "ntp"}}, "[clock] source must be one of auto, gps, timesync"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "tcp:a:1", "unsigned": True,
      "radio": RADIO, "home": {"lat_deg": 1, "lon_deg": 0, "alt_m": 0},
      "gcs_link": "udpout:127.0.0.1:14550", "gcs_peer": "127.0.0.1:14550"},
     "only a udpin gcs_link takes a peer"),
    ({"sysid": 2, "autopilot": "px4", "autopilot_link": "tcp:a:1", "unsigned": True,
      "radio": RADIO, "home": {"lat_deg": 1, "lon_deg": 0, "alt_m": 0},
      "gcs_link": "udpin:127.0.0.1:14550", "gcs_peer": "14550"}, "expected HOST:PORT"),
])
def test_bad_configuration_is_one_line_naming_it(table, says) -> None:
    with pytest.raises(CompanionConfigError) as err:
        build(table)
    assert says in str(err.value) and "\n" not in str(err.value)


def test_toml_config_and_flags(tmp_path) -> None:
    """A TOML file configures the companion; flags win over it; a typo is named."""
    cfg_file = tmp_path / "follower.toml"
    cfg_file.write_text('sysid = 4\nautopilot = "px4"\nautopilot_link = "tcp:127.0.0.1:5760"\n'
                        'unsigned = true\n[radio]\nlink = "udp:0.0.0.0:14600"\n'
                        'broadcast = "10.0.0.255:14600"\n[home]\nlat_deg = 47.0\n'
                        'lon_deg = 8.0\nalt_m = 400.0\n[adapter]\nroll_tc_s = 0.6\n')
    out = subprocess.run([sys.executable, "-m", "leader_brain.cli", "follower", "--config",
                          str(cfg_file), "--sysid", "9"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2
    assert out.stderr.strip() == ("swarm follower: error: sysid must be 1..6 (the autopilot's "
                                  "system id = swarm index + 1), got 9")
    cfg = build(read_toml(cfg_file))
    assert (cfg.sysid, cfg.home.lat_deg, cfg.adapter.roll_tc_s) == (4, 47.0, 0.6)
    assert cfg.radio.broadcast == "10.0.0.255:14600"


def test_the_companion_runtime_needs_no_torch_and_no_simulation() -> None:
    """What a companion imports: the runtime only the firmware (numpy, pymavlink); the
    ``swarm follower`` command no torch, gymnasium, onnx or jsbsim."""
    probe = ("import sys; import {mod}; print(sorted({{m.split('.')[0] for m in sys.modules}} "
             "& {{'torch', 'gymnasium', 'onnx', 'onnxruntime', 'jsbsim', 'swarm_sitl', "
             "'leader_brain'}}))")
    for mod, allowed in (("follower_firmware.companion.runtime", "[]"),
                         ("leader_brain.commands.follower", "['leader_brain', 'swarm_sitl']")):
        out = subprocess.run([sys.executable, "-c", probe.format(mod=mod)], capture_output=True,
                             text=True, timeout=60, check=True)
        assert out.stdout.strip() == allowed, (mod, out.stdout)


def test_mesh_radio_hears_its_listed_peers_only() -> None:
    """Unicast to every listed peer; a datagram from an address not listed is dropped
    unread (a stranger on the mesh cannot even reach the firmware's parser)."""
    a, b = free_udp_port(), free_udp_port()
    radio = open_radio(f"udp:127.0.0.1:{a}", peers=(f"127.0.0.1:{b}",))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as peer, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stranger:
        peer.bind(("127.0.0.1", b))
        peer.settimeout(2.0)
        stranger.bind(("127.0.0.1", 0))
        pkt = pack_air(AirPacket(2, None, 1, b"\xfd" + bytes(11)))
        radio.send(pkt)
        assert peer.recv(4096) == pkt
        stranger.sendto(pkt, ("127.0.0.1", a))
        assert radio.recv(2.0) == [] and radio.strangers == 1
        peer.sendto(pkt, ("127.0.0.1", a))
        assert radio.recv(2.0) == [pkt]
    radio.close()
    with pytest.raises(LinkError, match="exactly one of the two"):
        open_radio(f"udp:127.0.0.1:{free_udp_port()}")
