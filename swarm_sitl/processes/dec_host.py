"""A follower's own actor in its vehicle process (a decentralized policy, ``RunConfig.dec_policy``).

The vehicle process (``swarm_sitl.processes.vehicle``) hosts the firmware's
:class:`~follower_firmware.dec_pilot.DecPilot`: it hands it every air packet its radio
delivered and every table the firmware routed to it, and at each decision instant asks it
for this UAV's setpoint, which the firmware then flies. This module builds the pilot from
the run's settings: the policy folder, the task geometry of the scenario, and the episode's
target, obstacle and initial formation (which every UAV knows from the flight plan, as the
env's agents do at reset). numpy only, no torch.
"""

from __future__ import annotations

import math

from follower_firmware.dec_actor import load_dec_policy
from follower_firmware.dec_pilot import DecPilot
from follower_firmware.link import Signing
from follower_firmware.local_observation import LocalTask
from follower_firmware.swarm import LEADER
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.scenario import firmware_params
from swarm_sitl.processes.run_config import RunConfig


def local_task(sc: Scenario) -> LocalTask:
    """What a follower's observation needs of the scenario's task."""
    bearing, length = sc.formation.goal_slots
    return LocalTask(limits=sc.model.limits, cruise_speed_mps=sc.formation.speed_mps,
                     slot_frame=sc.formation.slot_frame,
                     slot_bearing_rad=tuple(math.radians(b) for b in bearing),
                     slot_length_m=tuple(length), dt_s=sc.model.dt_s)


def make_pilot(cfg: RunConfig, node: int, sc: Scenario,
               signing: Signing | None) -> DecPilot | None:
    """Follower ``node``'s pilot for a run with a dec policy; None for the leader's vehicle
    (the leader process runs the leader's actor) or a run without one."""
    if cfg.dec_policy is None or node == LEADER:
        return None
    setup = cfg.load_episode().setup
    goal = (setup.target[0], setup.obstacle[0], float(setup.ref_heading_rad[0]))
    return DecPilot(node, load_dec_policy(cfg.dec_policy), local_task(sc), firmware_params(sc),
                    goal, setup.state[0], cfg.warmup_s, signing)
