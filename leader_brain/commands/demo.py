"""``swarm demo``: one SITL flight of the six, watched live, in well under a minute."""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time

import numpy as np

from leader_brain.bridge import mission_from_scenario
from leader_brain.commands import add_backend_arg, check_backend, check_seed, check_speedup
from leader_brain.errors import PACKAGE
from leader_brain.runtime.mission import Mission
from leader_brain.sitl.flight import FlightSpec, fly, new_log_dir
from leader_brain.sitl.monitor import SwarmPicture
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.scenario import sitl_episode
from swarm_sitl.processes.launcher import Launcher, free_udp_ports

DEMO_SPEEDUP = 5.0
REFRESH_S = 0.5
SUMMARY_FIELDS = ("outcome", "reached_target", "steps", "sim_time_s", "wall_time_s",
                  "realtime_factor", "collisions", "comm_failures", "formation_error_mean_m",
                  "transmissions", "packets_dropped", "bad_packets", "failsafe_events")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``demo`` subcommand."""
    p = subparsers.add_parser(
        "demo", help="fly the six UAVs in SITL with the shipped policy and a live view",
        description="Realtime SITL flight (default x5) of the keep task with the shipped "
        "policy, or the slot controller if no policy is shipped; prints the summary and "
        "where the .tlog, track plot and summary are.")
    p.add_argument("--seed", type=int, default=0, help="episode seed (default: 0)")
    p.add_argument("--speedup", type=float, default=DEMO_SPEEDUP,
                   help=f"simulation seconds per wall second (default: {DEMO_SPEEDUP:g})")
    add_backend_arg(p)
    p.set_defaults(func=run)


class LiveView:
    """The demo's own ground station: telemetry on a private port, redrawn twice a second."""

    def __init__(self, mission: Mission, ref_heading_rad: float) -> None:
        self.port = free_udp_ports(1)[0]
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", self.port))
        self.sock.setblocking(False)
        self.picture = SwarmPicture(mission, ref_heading_rad)
        self.redraw = sys.stdout.isatty()
        self.start = time.monotonic()
        self.next_draw = self.start

    def __call__(self, launcher: Launcher) -> None:
        """Drain the socket; redraw when due (called by the launcher's supervision loop)."""
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                break
            self.picture.feed(data, time.monotonic() - self.start)
        if time.monotonic() >= self.next_draw:
            self.picture.now_s = time.monotonic() - self.start
            text = self.picture.render()
            sys.stdout.write(("\x1b[H\x1b[2J" if self.redraw else "") + text + "\n\n")
            sys.stdout.flush()
            self.next_draw += REFRESH_S if self.redraw else 5 * REFRESH_S

    def close(self) -> None:
        """Release the port."""
        self.sock.close()


def run(args: argparse.Namespace) -> int:
    """Fly, watch, then report."""
    check_seed(args.seed)
    check_speedup(args.speedup)
    check_backend(args.backend)
    sc = load_scenario("keep")
    episode = sitl_episode(sc, args.seed)
    view = LiveView(mission_from_scenario(sc), float(episode.setup.ref_heading_rad[0]))
    log_dir = new_log_dir()
    spec = FlightSpec(scenario=sc, seed=args.seed, clock="realtime", speedup=args.speedup,
                      gcs_url=f"udpout:127.0.0.1:{view.port}", log_dir=log_dir,
                      episode=episode, backend=args.backend)
    try:
        flight = fly(spec, on_tick=view)
    finally:
        view.close()
    s = flight.summary
    if s is None or s.get("steps") is None:
        print(f"swarm demo: {flight.reason}\nlogs: {flight.log_dir}", file=sys.stderr)
        return flight.exit_code
    leader = json.loads((flight.log_dir / "leader.json").read_text())
    tracks = np.load(flight.tracks_path)
    try:
        from leader_brain.learning.plots import plot_tracks
    except ModuleNotFoundError as exc:
        plot = f"skipped ({exc.name} is not installed: pip install '{PACKAGE}[train]')"
    else:
        plot = str(plot_tracks(tracks[:, None, :, :2], np.array([s["steps"]]),
                               np.array([leader["target"]]), np.array([leader["obstacle"]]),
                               [s["outcome"]], flight.log_dir / "tracks.png",
                               f"SITL demo, seed {args.seed}, {flight.pilot}", max_episodes=1))
    print(f"pilot: {flight.pilot}")
    print(json.dumps({k: s[k] for k in SUMMARY_FIELDS}, indent=2))
    print(f"summary:    {flight.summary_path}")
    print(f"tlog:       {flight.tlog_path}   (replay: swarm monitor --link {flight.tlog_path})")
    print(f"track plot: {plot}")
    print("attach a ground station to a live flight:\n"
          "  swarm sitl --clock realtime --speedup 1    # telemetry to udp 127.0.0.1:14550\n"
          "  QGroundControl: listens on UDP 14550 by default, the six vehicles appear\n"
          "  MAVProxy:       mavproxy.py --master=udpin:127.0.0.1:14550\n"
          "  or this view:   swarm monitor --link udpin:127.0.0.1:14550")
    if flight.reason is not None:
        print(f"swarm demo: {flight.reason}", file=sys.stderr)
    return flight.exit_code
