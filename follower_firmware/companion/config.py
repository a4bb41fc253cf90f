"""What a companion is told: ``CompanionConfig``, from a TOML file and/or flags.

A TOML file (every key optional where a flag gives it; flags win)::

    sysid = 3                                  # the autopilot's SYSID_THISMAV / MAV_SYS_ID
    autopilot = "arduplane"                    # or "px4"
    autopilot_link = "serial:/dev/ttyAMA0:921600"   # or udp:HOST:PORT, tcp:HOST:PORT
    key_file = "/home/pi/.config/swarm-sitl/swarm.key"  # the ground key; uav3's link key
                                               # in swarm.key.links/uav3.key
    gcs_link = "udpout:10.0.0.100:14550"       # optional: the ground station
    # gcs_peer = "10.0.0.100:14550"            # with a udpin gcs_link: the only station
    leader_link = "udpout:127.0.0.1:14777"     # sysid 1 only: where swarm fly listens

    [radio]
    link = "udp:0.0.0.0:14600"                 # or serial:/dev/ttyUSB0:57600
    peers = ["10.0.0.1:14600", "10.0.0.2:14600"]   # unicast, or:
    # broadcast = "10.0.0.255:14600"

    [home]                                     # the swarm's shared home (the same everywhere)
    lat_deg = -35.363261
    lon_deg = 149.165230
    alt_m = 584.0

    [clock]
    source = "auto"                            # auto (GPS, else TIMESYNC), gps, timesync, system
    timeout_s = 30.0

    [firmware]                                 # FirmwareParams fields (the scenario's)
    [adapter]                                  # AdapterConfig fields (the autopilot's tuning)

Every mistake is one line that names the key or flag and what was written.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from follower_firmware.autopilot.base import AdapterConfig
from follower_firmware.companion.clock import SOURCES
from follower_firmware.params import FirmwareParams, Home
from follower_firmware.swarm import NUM_UAVS

AUTOPILOTS = ("arduplane", "px4")
AUTOPILOT_SCHEMES = ("serial", "udp", "tcp")
_TOP = ("sysid", "autopilot", "autopilot_link", "key_file", "unsigned", "gcs_link",
        "gcs_peer", "leader_link", "radio", "home", "clock", "firmware", "adapter")
_TABLES = {"radio": ("link", "peers", "broadcast"), "home": ("lat_deg", "lon_deg", "alt_m"),
           "clock": ("source", "timeout_s")}


class CompanionConfigError(ValueError):
    """A configuration the companion cannot run with (one line)."""


@dataclass(frozen=True)
class RadioConfig:
    """The radio link between companions (``follower_firmware.companion.radio``)."""

    link: str
    peers: tuple[str, ...] = ()
    broadcast: str | None = None


@dataclass(frozen=True)
class CompanionConfig:
    """Everything ``swarm follower`` needs (module doc)."""

    sysid: int
    autopilot: str
    autopilot_link: str
    radio: RadioConfig
    home: Home
    key_file: Path | None
    """the ground key of the key set; None only with ``unsigned``"""
    gcs_link: str | None = None
    gcs_peer: tuple[str, int] | None = None
    """a udpin ``gcs_link``'s only peer; without it a udpin station link answers whoever
    sent last, as MAVProxy's udpin does"""
    leader_link: str | None = None
    clock_source: str = "auto"
    clock_timeout_s: float = 30.0
    firmware: FirmwareParams = field(default_factory=FirmwareParams)
    adapter: AdapterConfig = field(default_factory=AdapterConfig)

    @property
    def is_leader(self) -> bool:
        """Whether this is the leader's companion (system 1, where swarm fly runs too)."""
        return self.sysid == 1


def read_toml(path: Path) -> dict[str, Any]:
    """The TOML file's table; CompanionConfigError (one line) if unreadable or not TOML."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as exc:
        raise CompanionConfigError(f"--config {path}: cannot read it ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise CompanionConfigError(f"--config {path}: not TOML ({exc})") from exc


def _unknown(table: dict[str, Any], known: tuple[str, ...], where: str) -> None:
    extra = sorted(set(table) - set(known))
    if extra:
        raise CompanionConfigError(f"{where}: unknown key {extra[0]!r} (known: "
                                   f"{', '.join(known)})")


def _sub(data: dict[str, Any], name: str) -> dict[str, Any]:
    table = data.get(name, {})
    if not isinstance(table, dict):
        raise CompanionConfigError(f"[{name}] must be a table, got {table!r}")
    return table


def _fields(cls: Any, table: dict[str, Any], where: str) -> Any:
    """A frozen dataclass of ``cls`` from a table of its field names (numbers only)."""
    names = tuple(f.name for f in dataclasses.fields(cls))
    _unknown(table, names, f"[{where}]")
    for key, value in table.items():
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise CompanionConfigError(f"[{where}] {key} must be a number, got {value!r}")
    try:
        return cls(**{k: float(v) for k, v in table.items()})
    except ValueError as exc:
        raise CompanionConfigError(f"[{where}]: {exc}") from exc


def parse_home(text: str) -> dict[str, float]:
    """``LAT,LON,ALT`` (degrees, degrees, metres AMSL) as a [home] table."""
    parts = text.split(",")
    try:
        lat, lon, alt = (float(p) for p in parts)
    except ValueError as exc:
        raise CompanionConfigError(f"--home {text!r}: expected LAT,LON,ALT, e.g. "
                                   "-35.363261,149.165230,584") from exc
    return {"lat_deg": lat, "lon_deg": lon, "alt_m": alt}


def _url(value: Any, what: str, schemes: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value.partition(":")[0] not in schemes \
            or not value.partition(":")[2]:
        forms = " or ".join(f"{s}:..." for s in schemes)
        raise CompanionConfigError(f"{what} {value!r}: use {forms}")
    return value


def _gcs_peer(value: Any, gcs: Any) -> tuple[str, int] | None:
    """``gcs_peer`` as (host, port): only beside a udpin ``gcs_link`` (one line otherwise)."""
    if value is None:
        return None
    if not isinstance(gcs, str) or gcs.partition(":")[0] not in ("udpin", "udp"):
        raise CompanionConfigError(f"gcs_peer {value!r}: only a udpin gcs_link takes a peer, "
                                   f"gcs_link is {gcs!r}")
    host, sep, port = str(value).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) <= 65535:
        raise CompanionConfigError(f"gcs_peer {value!r}: expected HOST:PORT, "
                                   "e.g. 10.0.0.100:14550")
    return host, int(port)


def build(data: dict[str, Any]) -> CompanionConfig:
    """The configuration a merged table (TOML with the flags laid over it) describes."""
    _unknown(data, _TOP, "config")
    for name, known in _TABLES.items():
        _unknown(_sub(data, name), known, f"[{name}]")
    sysid = data.get("sysid")
    if isinstance(sysid, bool) or not isinstance(sysid, int) or not 1 <= sysid <= NUM_UAVS:
        raise CompanionConfigError(f"sysid must be 1..{NUM_UAVS} (the autopilot's system id "
                                   f"= swarm index + 1), got {sysid!r}")
    autopilot = data.get("autopilot")
    if autopilot not in AUTOPILOTS:
        raise CompanionConfigError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got "
                                   f"{autopilot!r}")
    link = _url(data.get("autopilot_link"), "autopilot_link", AUTOPILOT_SCHEMES)
    radio = _sub(data, "radio")
    peers = radio.get("peers", [])
    if not isinstance(peers, list | tuple) or not all(isinstance(p, str) for p in peers):
        raise CompanionConfigError(f"[radio] peers must be a list of HOST:PORT, got {peers!r}")
    broadcast = radio.get("broadcast")
    if broadcast is not None and not isinstance(broadcast, str):
        raise CompanionConfigError(f"[radio] broadcast must be HOST:PORT, got {broadcast!r}")
    radio_cfg = RadioConfig(_url(radio.get("link"), "radio link", ("udp", "serial")),
                            tuple(peers), broadcast)
    if radio_cfg.link.startswith("udp:") and bool(peers) == (broadcast is not None):
        raise CompanionConfigError(f"radio {radio_cfg.link}: a udp radio needs its peers or one "
                                   "broadcast address (--radio-peer or --radio-broadcast), "
                                   "not both")
    if radio_cfg.link.startswith("serial:") and (peers or broadcast is not None):
        raise CompanionConfigError(f"radio {radio_cfg.link}: peers and broadcast are for a udp: "
                                   "radio")
    home_t = _sub(data, "home")
    if set(home_t) != set(_TABLES["home"]):
        raise CompanionConfigError("the swarm's home is needed (--home LAT,LON,ALT or a [home] "
                                   "table with lat_deg, lon_deg, alt_m): GPS positions are "
                                   "placed in the swarm's frame from it")
    home = _fields(Home, home_t, "home")
    unsigned = bool(data.get("unsigned", False))
    key = data.get("key_file")
    if key is None and not unsigned:
        raise CompanionConfigError("a key file is needed (--key-file or key_file: the ground key "
                                   "of the set `swarm key new` issued), or --unsigned")
    if key is not None and unsigned:
        raise CompanionConfigError("give --key-file or --unsigned, not both")
    clock = _sub(data, "clock")
    source = clock.get("source", "auto")
    if source not in SOURCES:
        raise CompanionConfigError(f"[clock] source must be one of {', '.join(SOURCES)}, got "
                                   f"{source!r}")
    if source == "timesync" and sysid == 1:
        raise CompanionConfigError("[clock] source 'timesync' is for followers: the leader's "
                                   "companion answers TIMESYNC (use gps, system or auto)")
    timeout = clock.get("timeout_s", 30.0)
    if isinstance(timeout, bool) or not isinstance(timeout, int | float) \
            or not (math.isfinite(timeout) and timeout > 0):
        raise CompanionConfigError(f"[clock] timeout_s must be a positive number of seconds, "
                                   f"got {timeout!r}")
    leader = data.get("leader_link")
    if (leader is None) == (sysid == 1):
        raise CompanionConfigError("--leader-link (where swarm fly listens) is for the leader's "
                                   f"companion, sysid 1, and needed there; sysid is {sysid}")
    gcs = data.get("gcs_link")
    schemes = ("udpin", "udpout", "udp", "serial", "tcp")
    gcs_peer = _gcs_peer(data.get("gcs_peer"), gcs)
    return CompanionConfig(
        sysid=sysid, autopilot=autopilot, autopilot_link=link, radio=radio_cfg, home=home,
        key_file=None if key is None else Path(key),
        gcs_link=None if gcs is None else _url(gcs, "gcs_link", schemes), gcs_peer=gcs_peer,
        leader_link=None if leader is None else _url(leader, "leader_link", schemes),
        clock_source=source, clock_timeout_s=float(timeout),
        firmware=_fields(FirmwareParams, _sub(data, "firmware"), "firmware"),
        adapter=_fields(AdapterConfig, _sub(data, "adapter"), "adapter"))
