"""Where the world meets the runtime: the :class:`Mission` a scenario implies.

The leader's runtime may not import ``swarm_sitl``; the sim core, the SITL harness and the
CLI, which have a :class:`swarm_sitl.model.config.Scenario`, turn it into the runtime's plain
numbers here, once.
"""

from __future__ import annotations

import math

from leader_brain.runtime.mission import Mission
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.radio_model import expected_command_delay_s


def mission_from_scenario(sc: Scenario) -> Mission:
    """The task geometry and limits of a scenario, as the leader knows them."""
    bearing, length = sc.formation.goal_slots
    m = sc.model
    return Mission(
        task=sc.task,
        slot_bearing_rad=tuple(math.radians(b) for b in bearing),
        slot_length_m=tuple(length),
        slot_frame=sc.formation.slot_frame,
        cruise_speed_mps=sc.formation.speed_mps, limits=m.limits, d_com_m=sc.comm.d_com_m,
        dt_s=m.dt_s, substeps=m.substeps,
        command_delay_s=expected_command_delay_s(sc.comm.radio),
    )
