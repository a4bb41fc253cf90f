"""Policy metadata checks, shared by the numpy and the ONNX runtimes (no I/O here).

Every policy file, folder or ``.onnx``, carries its metadata (``policy.json`` fields); a
policy is flown only when its format, observation/action layout, task, comm variant and
action limits are this build's and this mission's.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from follower_firmware.kinematics import FlightLimits
from follower_firmware.policy_file import FORMAT_VERSION, PolicyFileError, check_format
from follower_firmware.swarm import NUM_UAVS
from leader_brain.runtime.observation import FOLLOWER_FEATURES, LEADER_FEATURES, OBS_DIM

__all__ = ["DEFAULT_COMM_VARIANT", "FORMAT_VERSION", "PolicyFileError", "check_fits",
           "check_format", "check_layout", "check_limits"]

DEFAULT_COMM_VARIANT = "protocol"
"""the comm variant of policy files that do not record one (written before it was recorded)"""


def check_layout(meta: dict[str, Any], where: str | Path) -> None:
    """PolicyFileError unless the policy reads this build's observation and writes its action.

    The layout is what the numbers mean, not only how many there are: a file built for
    another observation layout must not be flown however its shapes look.
    """
    want = {"obs_dim": OBS_DIM, "act_dim": 2 * NUM_UAVS, "leader_features": LEADER_FEATURES,
            "follower_features": FOLLOWER_FEATURES}
    got = {k: meta.get(k) for k in want}
    if got != want:
        bad = ", ".join(f"{k} {got[k]!r} (this build: {v})" for k, v in want.items()
                        if got[k] != v)
        raise PolicyFileError(f"{where}: observation/action layout differs: {bad}; "
                              "export a policy trained with this version")


def check_limits(meta: dict[str, Any], limits: FlightLimits) -> None:
    """PolicyFileError unless the policy scales its actions to these limits.

    A policy trained with other limits would command other accelerations than it learned.
    """
    scale = [float(v) for v in meta.get("action_scale", ())]
    want = [limits.a_v_max_mps2, limits.alpha_phi_max_radps2]
    if len(scale) != 2 or not np.allclose(scale, want, rtol=1e-6, atol=0.0):
        raise PolicyFileError(f"the policy scales actions to (a_v, alpha_phi) = {scale}, but the "
                              f"mission's limits are {want}: retrain or fix the mission")


def check_fits(meta: dict[str, Any], task: str, comm_variant: str) -> None:
    """PolicyFileError unless the policy was trained for this task and comm variant.

    A policy sees the world through its task's observation and its variant's deliveries;
    flown elsewhere it fails silently (a keep policy on the change task: 0 % success).
    """
    trained = (meta.get("task"), meta.get("comm_variant", DEFAULT_COMM_VARIANT))
    if trained != (task, comm_variant):
        raise PolicyFileError(
            f"the policy was trained for task {trained[0]!r} with comm variant "
            f"{trained[1]!r}, but the scenario is task {task!r} with comm variant "
            f"{comm_variant!r} (--force flies it anyway)")
