"""A companion run's deployable processes: ``swarm follower`` per UAV and ``swarm fly``.

With ``swarm sitl --autopilot arduplane|px4`` in realtime the SITL runs what deploys, with
the arguments ``docs/deployment.md`` gives for an aircraft:

* UAV N's companion: ``swarm follower --sysid N --autopilot A --autopilot-link
  serial:PORT:921600 --radio udp:127.0.0.1:R --radio-peer 127.0.0.1:M --home=... --key-file
  ...`` (on the leader's UAV with ``--leader-link udpout:127.0.0.1:L``), plus a
  ``--config followerN.toml`` holding the scenario's ``[firmware]`` limits and range and the
  ``[adapter]`` tuning for the airframe, as a user writes them for an aircraft. PORT is the
  airframe's pty (``swarm_sitl.processes.air_node``), M its radio modem. Its ground-station
  link, ``--gcs udpin:127.0.0.1:G --gcs-peer 127.0.0.1:ROUTER``, reaches the run's
  ground-station router, so MAVProxy, QGroundControl, dronekit and MAVSDK see the companions
  as they see the lockstep vehicles.
* the leader: ``swarm fly --plan leader.json --link udpin:127.0.0.1:L`` with its start-up
  checks, on the wall clock.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from follower_firmware.autopilot import AdapterConfig
from follower_firmware.params import Home
from follower_firmware.surfaces import SurfaceGains
from leader_brain.bridge import mission_from_scenario
from leader_brain.runtime.leader_process import LeaderConfig
from swarm_sitl.autopilots.base import LOOP_HZ
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.scenario import firmware_params
from swarm_sitl.processes.air_node import tty_link_path
from swarm_sitl.processes.run_config import HOST, RunConfig

BAUD = 921600
PATH_DELAY_S = 0.25
"""seconds from the leader's decision (the state it decided on) to its setpoints' effect on
the followers through the deployed processes, on this 2-core machine under load: the age of
a setpoint as it goes on the air was 220-270 ms (median, load 20-27), then the hop to its
follower and that follower's next step. ``swarm fly`` predicts the followers that far past
each decision, as it does for a radio's delay (``Mission.command_delay_s``); with 0 the
formation oscillates and breaks within 15 s on seed 0, with 0.25 s it flies as in lockstep"""
START_WAIT_S = 60.0
"""``swarm fly``'s --silent-s and --heard-s in a companion run: twelve processes start on
the machine at once, and the air opens only once all six followers are on their ports"""


def companion_mission(sc: Scenario) -> dict[str, Any]:
    """The plan's mission for ``swarm fly`` in a companion run: the scenario's, with the
    deployed path's own delay added to the radio's (:data:`PATH_DELAY_S`)."""
    mission: dict[str, Any] = json.loads(mission_from_scenario(sc).to_json())
    mission["command_delay_s"] = float(mission["command_delay_s"]) + PATH_DELAY_S
    return mission


def adapter_config(cfg: RunConfig) -> AdapterConfig:
    """The adapter's tuning for the run's airframe: its speed range, its cruise throttle
    (PX4's ``FW_THR_TRIM`` as set for it) and the personality's loop rate."""
    lim = cfg.load_scenario().model.limits
    trim = SurfaceGains().throttle_trim if cfg.backend == "jsbsim" else 0.5
    return AdapterConfig(v_min_mps=lim.v_min_mps, v_max_mps=lim.v_max_mps, thrust_trim=trim,
                         rate_loop_hz=LOOP_HZ)


def _table(name: str, values: dict[str, float]) -> str:
    return f"[{name}]\n" + "".join(f"{k} = {float(v)!r}\n" for k, v in values.items())


def write_follower_toml(cfg: RunConfig, path: Path) -> None:
    """The firmware's and the adapter's settings for the run's scenario and airframe."""
    fw = dataclasses.asdict(firmware_params(cfg.load_scenario()))
    path.write_text(_table("firmware", fw) + "\n"
                    + _table("adapter", dataclasses.asdict(adapter_config(cfg))))


def follower_argv(cfg: RunConfig, node: int, toml: Path) -> list[str]:
    """``swarm follower`` for UAV ``node + 1`` of the run (module doc)."""
    sysid = node + 1
    home = Home()
    assert cfg.key_file is not None  # a companion run flies signed (RunConfig checks it)
    argv = [sys.executable, "-m", "leader_brain.cli", "follower", "--config", str(toml),
            "--sysid", str(sysid), "--autopilot", cfg.autopilot,
            "--autopilot-link", f"serial:{tty_link_path(cfg.log_dir, sysid)}:{BAUD}",
            "--radio", f"udp:{HOST}:{cfg.companion_radio_ports[node]}",
            "--radio-peer", f"{HOST}:{cfg.modem_ports[node]}",
            f"--home={home.lat_deg},{home.lon_deg},{home.alt_m}",
            "--key-file", cfg.key_file]
    if cfg.router_port:  # the run's ground-station router knows UAV N by its port
        argv += ["--gcs", f"udpin:{HOST}:{cfg.gcs_ports[node]}",
                 "--gcs-peer", f"{HOST}:{cfg.router_port}"]
    if sysid == 1:
        argv += ["--leader-link", f"udpout:{HOST}:{cfg.companion_port}"]
    return argv


def companion_argvs(cfg: RunConfig) -> list[list[str]]:
    """Every UAV's ``swarm follower``, its settings file written beside the run's logs."""
    out = []
    for node in range(len(cfg.vehicle_ports)):
        toml = Path(cfg.log_dir) / f"follower{node + 1}.toml"
        write_follower_toml(cfg, toml)
        out.append(follower_argv(cfg, node, toml))
    return out


def fly_companion_argv(leader: LeaderConfig, plan: Path, cfg: RunConfig) -> list[str]:
    """``swarm fly`` on the leader's companion link, listening where its follower sends."""
    argv = [sys.executable, "-m", "leader_brain.cli", "fly", "--plan", str(plan),
            "--link", f"udpin:{HOST}:{cfg.companion_port}", "--clock", "realtime",
            "--silent-s", str(START_WAIT_S), "--heard-s", str(START_WAIT_S)]
    argv += (["--policy", leader.policy] if leader.policy is not None
             else ["--controller", str(leader.controller)])
    argv += ["--key-file", str(leader.key_file)]
    if leader.counters_path is not None:
        argv += ["--counters", leader.counters_path]
    return argv
