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
        target_x_m=sc.target.x_m, target_y_m=sc.target.y_m,
        target_radius_m=sc.target.radius_m,
        obstacle_x_m=sc.obstacle.x_m, obstacle_y_m=sc.obstacle.y_m,
        obstacle_radius_m=sc.obstacle.radius_m,
        cruise_speed_mps=sc.formation.speed_mps,
        v_min_mps=m.v_min_mps, v_max_mps=m.v_max_mps, phi_max_rad=m.phi_max_rad,
        w_max_radps=m.w_max_radps, a_v_max_mps2=m.a_v_max_mps2,
        alpha_phi_max_radps2=m.alpha_phi_max_radps2,
        d_com_m=sc.comm.d_com_m, d_cra_m=sc.comm.d_cra_m, dt_s=m.dt_s, g_mps2=m.g_mps2,
        substeps=m.substeps,
        command_delay_s=expected_command_delay_s(sc.comm.radio),
    )
