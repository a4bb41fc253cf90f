"""The attacks an outsider on the link can try, replayed against a live lockstep flight.

The outsider is another process on the machine: it holds the ground-station port (as an
unkeyed MAVProxy would), knows every port of the run (it reads no secret: not the key, not
the run token), and sends, every supervision tick, everything the issue lists. The attacked
flight must be the unattacked flight of the same seed: same outcome, steps, formation error
and tracks.
"""

from __future__ import annotations

import json
import math
import secrets
import socket
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v10 import common as mavlink1

from follower_firmware.keys import read_key
from follower_firmware.link import COMPANION_LINK, MavCodec, Signing, mavlink
from follower_firmware.messages import LEADER_COMPID, encode_state, setpoint_message
from follower_firmware.params import FirmwareParams
from leader_brain.sitl.flight import Flight, FlightSpec, fly
from swarm_sitl.model.config import load_scenario
from swarm_sitl.processes import wire
from swarm_sitl.processes.launcher import Launcher, free_udp_ports

SEED = 3
PARAM_ATTACKS = (("FS_SHORT_S", 0.05), ("FS_LONG_S", 0.1), ("TELEM_HZ", 0.0),
                 ("UPLINK_PERIOD_S", 30.0))
STATE = np.array([200.0, -380.0, math.pi / 2, 0.1, 15.0, 0.02])


class Outsider:
    """Everything the issue tried, sent again at every supervision tick."""

    def __init__(self, gcs_port: int) -> None:
        self.gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs.bind(("127.0.0.1", gcs_port))
        self.gcs.setblocking(False)
        self.raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.raw.bind(("127.0.0.1", 0))
        self.vehicles: dict[int, tuple[str, int]] = {}
        self.captured: list[bytes] = []
        self.params_seen: dict[str, set[float]] = {pid: set() for pid, _ in PARAM_ATTACKS}
        self.hijacks_refused: list[int] = []
        """per tick with telemetry flowing: how many of the 3 ports could not be bound"""
        self.sent = 0
        self.parser = MavCodec(255, 190)
        self.frames = self._frames()

    @staticmethod
    def _frames() -> list[bytes]:
        p = FirmwareParams()
        unsigned_77 = MavCodec(77, 1)
        as_leader = MavCodec(1, LEADER_COMPID)
        wrong_key = MavCodec(1, LEADER_COMPID,
                             signing=Signing(secrets.token_bytes(32), COMPANION_LINK))
        v1 = mavlink1.MAVLink(None, srcSystem=255, srcComponent=190)
        out = []
        for target in range(1, 7):
            roll = setpoint_message(target, 1.5, 0.5, 0.61, p)
            out += [unsigned_77.encode(roll), as_leader.encode(roll), wrong_key.encode(roll)]
            for pid, value in PARAM_ATTACKS:
                msg = mavlink.MAVLink_param_set_message(target, 1, pid.encode(), value,
                                                        mavlink.MAV_PARAM_TYPE_REAL32)
                out += [unsigned_77.encode(msg), wrong_key.encode(msg),
                        bytes(mavlink1.MAVLink_param_set_message(
                            target, 1, pid.encode(), value, 9).pack(v1))]
            out.append(unsigned_77.encode(mavlink.MAVLink_set_mode_message(target, 1, 3)))
            out.append(unsigned_77.encode(mavlink.MAVLink_param_request_read_message(
                target, 1, b"FS_SHORT_S", -1)))  # a read: answered, and checked below
        nan_state = STATE.copy()
        nan_state[0] = math.nan
        out += [encode_state(4, nan_state, 10.0), encode_state(4, STATE, 1e6),
                unsigned_77.encode(mavlink.MAVLink_system_time_message(0, 10**6))]
        out += [b"F", b"\xfd" * 60000, secrets.token_bytes(200)]
        return out

    def tick(self, launcher: Launcher) -> None:
        """One burst: read telemetry, then attack every port an outsider can reach."""
        # "live": the whole run is up (a process that ended at the flight's end frees its port)
        live = (self._listen() and len(self.vehicles) == 6
                and all(c.poll() is None for c in launcher.children))
        cfg = launcher.cfg
        internal = [cfg.radio_port, *cfg.vehicle_ports]
        mavlink_ports = [cfg.companion_port, cfg.leader_port, *cfg.vehicle_ports,
                         cfg.radio_port]
        forged = [wire.finish_msg(), wire.air_msg(200, [b"SA\x01\xc8\xff\x00x"]),
                  b"c\x02" + b'{"bad_packets": -1000000, "failsafe_events": -5}',
                  wire.truth_msg(3, 1.0, STATE * 0), wire.hello_msg(1),
                  wire.reply_msg(5, 2, STATE, [])]
        for port in internal:
            for datagram in forged:
                self._send(datagram, ("127.0.0.1", port))
        for port in mavlink_ports:
            for frame in self.frames[::7]:
                self._send(frame, ("127.0.0.1", port))
        for addr in self.vehicles.values():
            for frame in self.frames + self.captured[-20:]:
                self.gcs.sendto(frame, addr)
                self.sent += 1
        if live:
            self.hijacks_refused.append(sum(not self._bound(port) for port in
                                            (cfg.companion_port, cfg.leader_port,
                                             cfg.radio_port)))

    def _send(self, data: bytes, addr: tuple[str, int]) -> None:
        self.raw.sendto(data, addr)
        self.sent += 1

    @staticmethod
    def _bound(port: int) -> bool:
        """Whether a second socket could take ``port`` (as the companion hijack did)."""
        thief = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        thief.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            thief.bind(("127.0.0.1", port))
        except OSError:
            return False
        finally:
            thief.close()
        return True

    def _listen(self) -> bool:
        """Take in the telemetry that arrived; whether any did."""
        heard = False
        while True:
            try:
                data, addr = self.gcs.recvfrom(65535)
            except BlockingIOError:
                return heard
            heard = True
            self.captured.append(data)  # signed telemetry, to replay
            for msg in self.parser.parse(data):
                self.vehicles[msg.get_srcSystem()] = addr
                if msg.get_type() == "PARAM_VALUE" and msg.param_id in self.params_seen:
                    self.params_seen[msg.param_id].add(round(msg.param_value, 6))

    def close(self) -> None:
        """Close both sockets."""
        self.gcs.close()
        self.raw.close()


def _fly(log_dir: Path, outsider: Outsider, gcs_port: int) -> Flight:
    spec = FlightSpec(scenario=load_scenario("keep"), seed=SEED, controller="slot",
                      gcs_url=f"udpout:127.0.0.1:{gcs_port}", log_dir=log_dir)
    flight = fly(spec, on_tick=outsider.tick)
    assert flight.result.ok, flight.result.message
    return flight


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory, keep_flight_seed3: Flight
            ) -> tuple[Flight, Flight, Outsider]:
    """The unattacked flight of the seed (the session's, conftest.py: no one on its ground
    station port either), the attacked one, and the outsider that attacked it."""
    gcs_port = free_udp_ports(1)[0]
    outsider = Outsider(gcs_port)
    try:
        attacked = _fly(tmp_path_factory.mktemp("attacked"), outsider, gcs_port)
    finally:
        outsider.close()
    return keep_flight_seed3, attacked, outsider


def test_the_attacked_flight_is_the_unattacked_one(flights: tuple[Flight, Flight, Outsider]
                                                   ) -> None:
    clean, attacked, outsider = flights
    assert outsider.sent > 1000 and len(outsider.vehicles) == 6
    print(f"outsider sent {outsider.sent} datagrams in {attacked.summary['wall_time_s']:.1f} s "
          f"of flight ({outsider.sent / attacked.summary['wall_time_s']:.0f}/s)")
    for key in ("outcome", "steps", "formation_error_mean_m", "collisions", "comm_failures",
                "transmissions", "failsafe_events"):
        assert attacked.summary[key] == clean.summary[key], key
    assert np.array_equal(np.load(attacked.tracks_path), np.load(clean.tracks_path))
    assert attacked.summary["vehicles_reporting"] == 6
    applied = {k: v["setpoints_applied"] for k, v in attacked.summary["vehicles"].items()}
    assert applied == {k: v["setpoints_applied"] for k, v in clean.summary["vehicles"].items()}
    assert attacked.summary["leader"]["decisions"] == clean.summary["leader"]["decisions"]


def test_every_attack_was_refused_and_counted(flights: tuple[Flight, Flight, Outsider]
                                              ) -> None:
    _, attacked, outsider = flights
    s = attacked.summary
    # Every bind failed while the run was up. A process that is ending closes its port
    # before it exits, so the last few live ticks may see ports free, and they stay free; a
    # port an outsider could take mid-run shows up as a free port before the end.
    refused = outsider.hijacks_refused
    taken = next((k for k, n in enumerate(refused) if n < 3), len(refused))
    assert taken > 5, refused
    assert len(refused) - taken <= 3, refused
    assert all(a >= b for a, b in zip(refused[taken:], refused[taken + 1:], strict=False)), \
        refused
    assert s["radio"]["foreign_datagrams"] > 0
    for counters in s["vehicles"].values():
        assert counters["refused_unsigned"] > 0 and counters["bad_signature"] > 0
        assert counters["mavlink1"] > 0
        assert counters["sim_foreign_datagrams"] == 0  # connected: the kernel dropped them
        assert all(v >= 0 for v in counters.values() if isinstance(v, int))
    assert s["bad_packets"] > 0
    # the outsider's oversize datagram reached the ground-station router, which dropped it
    # unread (the vehicles sit behind it; their other ports are connected sockets)
    router = json.loads((attacked.log_dir / "gcs_router.json").read_text())
    assert router["aggregate_oversize"] > 0
    assert sum(v for k, v in s["leader"].items() if k.startswith("rejected_")) == 0


def test_run_json_is_private_and_no_output_holds_the_key(
        flights: tuple[Flight, Flight, Outsider], swarm_key_file: Path) -> None:
    _, attacked, _ = flights
    assert (attacked.log_dir / "run.json").stat().st_mode & 0o777 == 0o600
    passphrase = swarm_key_file.read_bytes().strip()
    key = read_key(swarm_key_file)
    for path in attacked.log_dir.iterdir():
        data = path.read_bytes()
        assert passphrase not in data and key not in data and key.hex().encode() not in data


def test_param_value_read_back_is_unchanged(flights: tuple[Flight, Flight, Outsider]) -> None:
    _, _, outsider = flights
    assert outsider.params_seen["FS_SHORT_S"] == {1.5}
