"""The baseline a decentralized residual policy corrects: each UAV's own slot command.

With ``--residual slot`` every UAV of a dec policy (``ppo-exp-dec``, ``ippo``) corrects a slot
command it computes itself from its own table of the swarm (``known[n, i]``, what
``follower_firmware.local_observation`` builds its observation from):

* a follower tracks its slot placed on the leader as it knows the leader
  (``follower_firmware.slot_tracking.local_slot_actions``, on board);
* the leader's row needs the target, its drift estimate and every follower's slot error (its
  turn limit): the task's slot controller (``leader_brain.runtime.controllers``) computes it
  on the leader's view of its own table (:func:`table_view`), in the env's multi-agent batch
  and in the SITL leader process alike.

With every table equal to the true states the six commands are the centralized slot
controller's six rows on the true states. The change task's column merge moves each slot by
a plan only the leader holds, so it is refused.
"""

from __future__ import annotations

import numpy as np

from follower_firmware.slot_tracking import local_slot_actions
from follower_firmware.swarm import NUM_UAVS
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.view import LeaderView


def table_view(table: np.ndarray, age_s: np.ndarray, ref_heading_rad: np.ndarray,
               target: np.ndarray, obstacle: np.ndarray, drift_mps: np.ndarray,
               mission: Mission) -> LeaderView:
    """The leader's view of a table: every UAV's state ``(N, 6, 6)`` as the leader knows it
    (its own first), their ages ``(N, 6)``, the world's reference heading ``(N,)`` (the
    slots' frame unless the mission's slots are in the leader's), the target and obstacle
    ``(N, 3)`` and the leader's drift estimate ``(N, 2)``. No prediction: a dec leader
    plans on its table as delivered, as its observation does."""
    heading = table[:, 0, 2] if mission.slot_frame == "leader" else ref_heading_rad
    return LeaderView(table[:, 0], table[:, 1:], age_s[:, 1:], heading, target, obstacle,
                      drift_mps)


class DecSlotBaseline:
    """The six UAVs' slot commands of a dec residual policy (see the module doc)."""

    def __init__(self, mission: Mission) -> None:
        if mission.task == "change":
            raise ValueError("--residual slot with a decentralized policy flies the keep and "
                             "obstacle tasks: on change the column merge moves every slot by "
                             "a plan only the leader holds; train change without --residual "
                             "or with a centralized algo")
        self.mission = mission
        self.controller = make_controller("slot", mission)
        """the task's slot controller, for the leader's row"""

    def leader(self, view: LeaderView) -> np.ndarray:
        """The leader's slot command ``(N, 2)`` on its view (:func:`table_view`)."""
        row: np.ndarray = self.controller(view)[:, 0]
        return row

    def followers(self, known: np.ndarray, ref_heading_rad: np.ndarray,
                  agents: np.ndarray | None = None) -> np.ndarray:
        """Follower ``agents``' own slot commands ``(N, A, 2)`` from their tables."""
        return local_slot_actions(known, ref_heading_rad, self.mission, agents)

    def __call__(self, view: LeaderView, known: np.ndarray,
                 ref_heading_rad: np.ndarray) -> np.ndarray:
        """All six commands ``(N, 6, 2)``: the leader's on ``view`` (its own table's), each
        follower's on its own table ``known[:, i]``."""
        out = np.empty((known.shape[0], NUM_UAVS, 2))
        out[:, 0] = self.leader(view)
        out[:, 1:] = self.followers(known, ref_heading_rad)
        return out

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start the leader's plan afresh for the selected episodes (the obstacle task's
        detour is planned at an episode's first decision)."""
        self.controller.reset(mask)
