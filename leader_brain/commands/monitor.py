"""``swarm monitor``: a live terminal ground station, or a replay of a .tlog."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from follower_firmware.link import LinkError, LinkTimeout, TlogLink, open_link
from leader_brain.bridge import mission_from_scenario
from leader_brain.errors import UserError
from leader_brain.sitl.monitor import SwarmPicture, mission_near
from swarm_sitl.model.config import load_scenario

DEFAULT_LINK = "udpin:127.0.0.1:14550"
REFRESH_S = 0.5


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``monitor`` subcommand."""
    p = subparsers.add_parser(
        "monitor", help="terminal ground-station view of the six vehicles (live or .tlog)",
        description="One row per vehicle: sysid, role, mode, position, speed, heading, hop "
        "count, link age and formation error. Reads standard MAVLink telemetry.")
    p.add_argument("--link", default=DEFAULT_LINK, metavar="URL|FILE.tlog",
                   help=f"where telemetry arrives, or a .tlog to replay (default: {DEFAULT_LINK})")
    p.add_argument("--speed", type=float, default=10.0,
                   help="replay: log seconds per wall second; 0 = as fast as possible "
                   "(default: 10)")
    p.add_argument("--once", action="store_true",
                   help="print only the final table (replay) or one table after 2 s (live)")
    p.set_defaults(func=run)


def _show(picture: SwarmPicture, redraw: bool) -> None:
    text = picture.render()
    if redraw:
        sys.stdout.write("\x1b[H\x1b[2J" + text + "\n")
    else:
        sys.stdout.write(text + "\n\n")
    sys.stdout.flush()


def replay(path: Path, speed: float, once: bool) -> SwarmPicture:
    """Replay a .tlog through the view, paced by its timestamps."""
    mission, ref = mission_near(path)
    picture = SwarmPicture(mission or mission_from_scenario(load_scenario("keep")), ref)
    redraw = sys.stdout.isatty() and not once
    link = TlogLink(path)
    start_wall, start_log, next_draw = time.monotonic(), None, -math.inf
    try:
        while True:
            try:
                time_s, frame = link.recv_record()
            except EOFError:
                break
            start_log = time_s if start_log is None else start_log
            log_s = time_s - start_log  # records are stamped on the epoch: show flight time
            if speed > 0:
                time.sleep(max(0.0, start_wall + log_s / speed - time.monotonic()))
            picture.feed(frame, log_s)
            if not once and log_s >= next_draw:
                _show(picture, redraw)
                next_draw = log_s + REFRESH_S * max(speed, 1.0)
    finally:
        link.close()
    _show(picture, redraw)
    return picture


def live(url: str, once: bool) -> None:
    """Listen on ``url`` and redraw every half second until Ctrl-C."""
    picture = SwarmPicture(mission_from_scenario(load_scenario("keep")))
    redraw = sys.stdout.isatty() and not once
    with open_link(url) as link:
        start = time.monotonic()
        next_draw = start + REFRESH_S
        while True:
            try:
                picture.feed(link.recv(REFRESH_S), time.monotonic() - start)
            except LinkTimeout:
                picture.now_s = time.monotonic() - start
            if time.monotonic() >= next_draw:
                if once and time.monotonic() - start < 2.0:
                    next_draw += REFRESH_S
                    continue
                _show(picture, redraw)
                if once:
                    return
                next_draw += REFRESH_S


def run(args: argparse.Namespace) -> int:
    """Replay a .tlog or watch a live link."""
    if not (math.isfinite(args.speed) and args.speed >= 0):
        raise UserError(f"--speed must be >= 0, got {args.speed}")
    try:
        if args.link.endswith(".tlog"):
            path = Path(args.link)
            if not path.exists():
                raise UserError(f"--link {args.link}: no such file")
            replay(path, args.speed, args.once)
        else:
            live(args.link, args.once)
    except LinkError as exc:
        raise UserError(str(exc)) from exc
    except OSError as exc:
        raise UserError(f"--link {args.link}: {exc}") from exc
    return 0
