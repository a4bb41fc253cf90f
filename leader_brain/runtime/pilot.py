"""Pilots: a policy, on its own or as a residual on top of a scripted controller.

A residual policy's physical action is ``clip(base + residual_scale * policy, +-max)``, where
``base`` is the controller's action and ``policy`` the policy's own physical action: the
controller flies the task and the policy learns corrections within ``residual_scale`` of
the limits. With ``residual_leader`` false the leader flies the controller's action
unchanged and the policy corrects the followers only. ``policy.json`` records ``residual``
(the controller's name, or none), ``residual_scale`` and ``residual_leader`` (default true);
training (``leader_brain.learning``), evaluation and the leader process all build the same
pilot from it here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from follower_firmware.residual import combine_residual, residual_scales
from leader_brain.runtime.controllers import CONTROLLERS, Controller, make_controller
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.observation import build_observation
from leader_brain.runtime.policy import Policy, PolicyFileError
from leader_brain.runtime.view import LeaderView


@dataclass(eq=False)
class PolicyPilot:
    """A policy flying the mission, residually on ``baseline`` when there is one."""

    policy: Policy
    mission: Mission
    baseline: Controller | None = None
    residual_scale: float = 1.0
    residual_leader: bool = True

    def __call__(self, view: LeaderView) -> np.ndarray:
        """Physical actions ``(N, 6, 2)``."""
        action = self.policy.act_physical(build_observation(view, self.mission))
        return self.on_baseline(view, action)

    def on_baseline(self, view: LeaderView, action: np.ndarray) -> np.ndarray:
        """The policy's physical ``action`` ``(N, 6, 2)`` on the view's baseline command
        (unchanged without a baseline)."""
        if self.baseline is None:
            return action
        lim = self.mission.limits
        limits = np.array([lim.a_v_max_mps2, lim.alpha_phi_max_radps2])
        return combine_residual(self.baseline(view), action,
                                residual_scales(self.residual_scale, self.residual_leader),
                                limits)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Start the baseline's plan afresh for the selected episodes."""
        if self.baseline is not None:
            self.baseline.reset(mask)


def make_policy_pilot(policy: Policy, mission: Mission) -> PolicyPilot:
    """The pilot a policy file describes (PolicyFileError for an unknown baseline)."""
    residual = str(policy.meta.get("residual") or "")
    if not residual:
        return PolicyPilot(policy, mission)
    if residual not in CONTROLLERS:
        raise PolicyFileError(f"policy.json: residual {residual!r} is not one of {CONTROLLERS}")
    return PolicyPilot(policy, mission, make_controller(residual, mission),
                       float(policy.meta.get("residual_scale", 1.0)),
                       bool(policy.meta.get("residual_leader", True)))
