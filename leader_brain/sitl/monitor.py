"""A terminal ground-station view of the swarm: one row per vehicle, live or from a .tlog.

It listens like any MAVLink ground station and reads only standard messages: HEARTBEAT
(mode in ``custom_mode``, ArduPlane's numbers: 15 GUIDED, 6 FBWB, 1 CIRCLE), GLOBAL_POSITION_INT
(position through the firmware's documented home, heading), VFR_HUD (airspeed) and
SYS_STATUS (``drop_rate_comm``). Columns: system id, role (sysid 1 is the leader), mode,
position x/y in metres, speed, heading (degrees, counter-clockwise from east, like the
model's psi), hop count, link age and formation error.

The hop count is the one each firmware advertises (NAMED_VALUE_INT "HOP", once a second);
until a vehicle's first one arrives, the monitor shows the hop count of the range graph
(``follower_firmware.protocol``) built from the positions it sees, marked with ``~``. Formation
error is the env's baseline error (``swarm_sitl.model.outcome.formation_errors``) against the
mission's slots, measured from the run's reference heading when a ``leader.json`` lies next
to the replayed .tlog, else from the leader's current heading.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from follower_firmware import protocol
from follower_firmware.failsafe import Mode
from follower_firmware.link import MavCodec
from follower_firmware.params import Home
from follower_firmware.swarm import NUM_UAVS
from leader_brain.runtime.mission import Mission
from swarm_sitl.model.outcome import formation_errors

MODES = {int(m): m.name for m in Mode}


@dataclass
class VehicleRow:
    """The latest of what one vehicle reported."""

    sysid: int
    mode: str = "?"
    x_m: float = math.nan
    y_m: float = math.nan
    speed_mps: float = math.nan
    heading_deg: float = math.nan
    drop_pct: float = 0.0
    hop: int | None = None
    """advertised by the firmware; None until heard"""
    last_s: float = -math.inf


class SwarmPicture:
    """Folds MAVLink frames into one row per vehicle; :meth:`render` draws the table."""

    def __init__(self, mission: Mission, ref_heading_rad: float | None = None,
                 home: Home | None = None) -> None:
        self.mission = mission
        self.ref_heading_rad = ref_heading_rad
        self.home = home or Home()
        self.rows: dict[int, VehicleRow] = {}
        self.codec = MavCodec(255, 190)
        self.now_s = 0.0
        self.frames = 0

    def feed(self, data: bytes, now_s: float) -> None:
        """Take one datagram (or tlog frame) received at ``now_s``."""
        self.now_s = max(self.now_s, now_s)
        for msg in self.codec.parse(data):
            sysid = msg.get_srcSystem()
            if not 1 <= sysid <= NUM_UAVS:
                continue
            row = self.rows.setdefault(sysid, VehicleRow(sysid))
            row.last_s = now_s
            self.frames += 1
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                row.mode = MODES.get(msg.custom_mode, str(msg.custom_mode))
            elif kind == "GLOBAL_POSITION_INT":
                row.x_m, row.y_m = self.home.to_local(msg.lat / 1e7, msg.lon / 1e7)
                if msg.hdg != 65535:
                    row.heading_deg = (90.0 - msg.hdg / 100.0 + 180.0) % 360.0 - 180.0
            elif kind == "VFR_HUD":
                row.speed_mps = float(msg.airspeed)
            elif kind == "SYS_STATUS":
                row.drop_pct = msg.drop_rate_comm / 100.0
            elif kind == "NAMED_VALUE_INT" and msg.name.rstrip("\x00") == "HOP":
                row.hop = int(msg.value)

    def positions(self) -> np.ndarray:
        """``(6, 2)`` positions, NaN for vehicles not seen."""
        pos = np.full((NUM_UAVS, 2), np.nan)
        for sysid, row in self.rows.items():
            pos[sysid - 1] = (row.x_m, row.y_m)
        return pos

    def hops(self) -> np.ndarray:
        """Hop counts of the range graph (UNREACHABLE for unseen vehicles)."""
        pos = self.positions()
        seen = ~np.isnan(pos).any(axis=1)
        adj = protocol.adjacency(np.nan_to_num(pos, nan=1e12), self.mission.d_com_m)
        adj &= seen[:, None] & seen[None, :]
        return protocol.hop_counts(adj)

    def formation_errors(self) -> np.ndarray:
        """Per-follower formation error ``(5,)`` in metres (NaN until seen)."""
        pos = self.positions()
        lead = self.rows.get(1)
        if lead is None or math.isnan(lead.x_m):
            return np.full(NUM_UAVS - 1, np.nan)
        if self.ref_heading_rad is not None and self.mission.slot_frame == "world":
            ref = self.ref_heading_rad
        else:
            ref = math.radians(lead.heading_deg) if not math.isnan(lead.heading_deg) else 0.0
        err: np.ndarray = formation_errors(pos[None], np.array([ref]),
                                           np.asarray(self.mission.slot_bearing_rad),
                                           np.asarray(self.mission.slot_length_m))[0]
        return err

    def render(self) -> str:
        """The table as text."""
        hops, errs = self.hops(), self.formation_errors()
        lines = [f"swarm monitor  t={self.now_s:8.1f} s  frames={self.frames}",
                 "sysid role      mode        x_m      y_m   speed  heading  hop  age_s  "
                 "form_err_m  drop%"]
        for sysid in range(1, NUM_UAVS + 1):
            row = self.rows.get(sysid)
            if row is None:
                lines.append(f"{sysid:5d} {'-':9s} (not heard)")
                continue
            role = "leader" if sysid == 1 else "follower"
            hop = hops[sysid - 1] if row.hop is None else row.hop
            mark = "~" if row.hop is None else " "
            hop_s = f"{mark}{hop:2d}" if hop < protocol.UNREACHABLE else "  -"
            err = "" if sysid == 1 or math.isnan(errs[sysid - 2]) else f"{errs[sysid - 2]:10.1f}"
            lines.append(
                f"{sysid:5d} {role:9s} {row.mode:9s} {row.x_m:8.1f} {row.y_m:8.1f} "
                f"{row.speed_mps:7.1f} {row.heading_deg:8.1f}  {hop_s} "
                f"{self.now_s - row.last_s:6.1f}  {err:>10s} {row.drop_pct:6.1f}")
        return "\n".join(lines)


def mission_near(tlog: Path) -> tuple[Mission | None, float | None]:
    """The mission and reference heading of a run, from ``leader.json`` beside its .tlog."""
    leader = Path(tlog).parent / "leader.json"
    if not leader.exists():
        return None, None
    data = json.loads(leader.read_text())
    return Mission.from_json(json.dumps(data["mission"])), float(data["ref_heading_rad"])
