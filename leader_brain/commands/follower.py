"""``swarm follower``: the follower firmware on a UAV's companion computer.

    swarm follower --config follower.toml
    swarm follower --sysid 3 --autopilot arduplane --autopilot-link serial:/dev/ttyAMA0:921600 \\
        --radio udp:0.0.0.0:14600 --radio-peer 10.0.0.1:14600 --radio-peer 10.0.0.2:14600 \\
        --home=-35.363261,149.165230,584 --key-file ~/.config/swarm-sitl/swarm.key

It flies the leader's setpoints through the autopilot's adapter (``arduplane``: GUIDED,
roll-only attitude targets, GUIDED_CHANGE_SPEED; ``px4``: offboard body rates), relays for
the others on the radio (UDP on a mesh, unicast to listed peers or broadcast; or a serial
telemetry radio), and places itself in the swarm's frame from the shared home by its
autopilot's GPS. Before it signs anything it sets its signing clock from the autopilot's
GPS time, else by TIMESYNC with the leader. On the leader's UAV it runs as sysid 1 with
``--leader-link`` where ``swarm fly`` listens. No torch, no simulation: the core install.
Details: docs/deployment.md.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import Any

from follower_firmware.companion.clock import SOURCES, ClockError
from follower_firmware.companion.config import (
    AUTOPILOTS,
    CompanionConfig,
    CompanionConfigError,
    build,
    parse_home,
    read_toml,
)
from follower_firmware.keys import KeyFileError
from follower_firmware.link import LinkError
from leader_brain.errors import UserError


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``follower`` subcommand."""
    p = sub.add_parser("follower", help="the follower firmware on a companion computer "
                       "(autopilot link + radio)", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--config", type=Path, metavar="FILE",
                   help="a TOML file of the settings below (flags win over it)")
    p.add_argument("--sysid", type=int, help="the autopilot's system id (swarm index + 1)")
    p.add_argument("--autopilot", choices=AUTOPILOTS, help="the autopilot's adapter")
    p.add_argument("--autopilot-link", metavar="URL",
                   help="serial:DEV:BAUD, udp:HOST:PORT or tcp:HOST:PORT: the autopilot's port")
    p.add_argument("--radio", metavar="URL",
                   help="udp:BIND_HOST:PORT (a mesh network) or serial:DEV:BAUD (a telemetry "
                   "radio)")
    p.add_argument("--radio-peer", action="append", default=None, metavar="HOST:PORT",
                   help="a udp radio's peer, unicast (repeat for each other companion)")
    p.add_argument("--radio-broadcast", metavar="HOST:PORT",
                   help="a udp radio's broadcast address, where the mesh allows broadcast")
    p.add_argument("--home", metavar="LAT,LON,ALT",
                   help="the swarm's shared home (degrees, degrees, metres AMSL); write "
                   "--home=LAT,LON,ALT when LAT is negative")
    p.add_argument("--key-file", type=Path, metavar="FILE",
                   help="the ground key of the set; this UAV's link key in FILE.links/")
    p.add_argument("--unsigned", action="store_true", help="no signing (a bench test only)")
    p.add_argument("--gcs", metavar="URL", help="the ground station's link (optional)")
    p.add_argument("--gcs-peer", metavar="HOST:PORT",
                   help="with --gcs udpin:...: the only ground station it answers (without "
                   "it, whoever sent last)")
    p.add_argument("--leader-link", metavar="URL",
                   help="sysid 1 only: the link to swarm fly, e.g. udpout:127.0.0.1:14777")
    p.add_argument("--clock", choices=SOURCES,
                   help="the signing clock's source (default auto: GPS, else TIMESYNC)")
    p.add_argument("--clock-timeout-s", type=float,
                   help="seconds to wait for the clock source (default 30)")
    p.set_defaults(func=run)


def merged_table(args: argparse.Namespace) -> dict[str, Any]:
    """The TOML table with the flags laid over it."""
    data: dict[str, Any] = read_toml(args.config) if args.config is not None else {}
    top = {"sysid": args.sysid, "autopilot": args.autopilot,
           "autopilot_link": args.autopilot_link, "gcs_link": args.gcs,
           "gcs_peer": args.gcs_peer,
           "leader_link": args.leader_link,
           "key_file": None if args.key_file is None else str(args.key_file.expanduser())}
    data.update({k: v for k, v in top.items() if v is not None})
    if args.unsigned:
        data["unsigned"] = True
    radio = dict(data.get("radio", {})) if isinstance(data.get("radio", {}), dict) else {}
    for key, value in (("link", args.radio), ("peers", args.radio_peer),
                       ("broadcast", args.radio_broadcast)):
        if value is not None:
            radio[key] = value
    data["radio"] = radio
    if args.home is not None:
        data["home"] = parse_home(args.home)
    clock = dict(data.get("clock", {})) if isinstance(data.get("clock", {}), dict) else {}
    for key, value in (("source", args.clock), ("timeout_s", args.clock_timeout_s)):
        if value is not None:
            clock[key] = value
    data["clock"] = clock
    return data


def config_of(args: argparse.Namespace) -> CompanionConfig:
    """The companion's configuration from ``--config`` and the flags; UserError if bad."""
    try:
        return build(merged_table(args))
    except CompanionConfigError as exc:
        raise UserError(str(exc)) from exc


def run(args: argparse.Namespace) -> int:
    """Build the companion and fly until SIGTERM or Ctrl-C."""
    from follower_firmware.companion.runtime import Companion, CompanionError

    cfg = config_of(args)
    try:
        companion = Companion(cfg)
    except (LinkError, KeyFileError, OSError, ValueError) as exc:
        raise UserError(str(exc)) from exc

    def stop(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(0)  # unwind through close(): the replay state is saved

    signal.signal(signal.SIGTERM, stop)
    try:
        companion.run()
    except (CompanionError, ClockError, LinkError) as exc:
        print(f"swarm follower: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # a port that fails under it (a USB-serial adapter unplugged)
        print(f"swarm follower: error: a link failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
    finally:
        companion.close()
    return 0
