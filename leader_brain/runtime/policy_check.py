"""The one check of a policy at load, run by every command that flies or ships one.

``swarm eval``, ``swarm sitl`` (and its leader process), ``swarm fly`` and ``swarm export``
call :func:`load_checked_policy`: a policy that cannot fly is refused with one line naming
what is wrong, before anything flies, instead of being flown into failsafe (every setpoint
rejected) or failing mid-flight with a traceback. A policy can fly when:

* its ``policy.json`` is a JSON object with the fields the runtime reads (``arch``,
  ``action_scale``, the layout), and its weights load;
* every weight and normaliser number is finite, the normaliser's variance is >= 0, and its
  mean and variance have one entry per observation feature;
* its actions are scaled to the mission's limits (a larger scale would command what the
  airframe cannot fly, and the followers reject such setpoints);
* a residual policy names a known controller and a finite ``residual_scale`` >= 0.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from leader_brain.runtime.controllers import CONTROLLERS
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.policy import (
    Policy,
    PolicyFileError,
    check_limits,
    load_policy,
    read_meta,
    resolve_policy_dir,
)

REQUIRED_META = ("arch", "action_scale", "obs_dim", "act_dim")
MAX_DETAIL_CHARS = 120
"""an error quotes at most this much of what it found"""


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= MAX_DETAIL_CHARS else text[:MAX_DETAIL_CHARS] + "..."


def check_meta(meta: Any, where: str | Path) -> None:
    """PolicyFileError unless ``meta`` (a parsed ``policy.json``) has what the runtime
    reads, with numbers that can fly."""
    if not isinstance(meta, dict):
        raise PolicyFileError(f"{where}: policy.json must be a JSON object, got "
                              f"{type(meta).__name__}")
    missing = [k for k in REQUIRED_META if k not in meta]
    if missing:
        raise PolicyFileError(f"{where}: policy.json lacks {', '.join(missing)}")
    try:
        scale = [float(v) for v in meta["action_scale"]]
    except (TypeError, ValueError):
        scale = []
    if len(scale) != 2 or not all(math.isfinite(v) and v > 0 for v in scale):
        raise PolicyFileError(f"{where}: action_scale must be two finite numbers > 0, got "
                              f"{_short(meta['action_scale'])}")
    residual = meta.get("residual") or ""
    if residual and residual not in CONTROLLERS:
        raise PolicyFileError(f"{where}: residual {_short(residual)} is not one of "
                              f"{CONTROLLERS}")
    if residual:
        value = meta.get("residual_scale", 1.0)
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not (ok and math.isfinite(value) and value >= 0):
            raise PolicyFileError(f"{where}: residual_scale must be a finite number >= 0, "
                                  f"got {_short(value)}")


def check_arrays(arrays: dict[str, np.ndarray], obs_dim: int, where: str | Path) -> None:
    """PolicyFileError unless the weights are finite and the normaliser fits and is valid."""
    for name, arr in sorted(arrays.items()):
        if not np.all(np.isfinite(arr)):
            raise PolicyFileError(f"{where}: weights {name!r} hold NaN or infinite values")
    for name in ("norm.mean", "norm.var"):
        if name in arrays and arrays[name].size != obs_dim:
            raise PolicyFileError(f"{where}: {name} has {arrays[name].size} entries, the "
                                  f"observation has {obs_dim}")
    if "norm.var" in arrays and np.any(arrays["norm.var"] < 0):
        raise PolicyFileError(f"{where}: norm.var is negative (a variance is >= 0)")


def check_policy(policy: Policy, mission: Mission | None, where: str | Path) -> None:
    """PolicyFileError unless a loaded policy can fly ``mission`` (limits unchecked when
    None)."""
    check_meta(policy.meta, where)
    arrays = getattr(policy, "arrays", None)
    if isinstance(arrays, dict):
        check_arrays(arrays, int(policy.meta["obs_dim"]), where)
    if mission is not None:
        try:
            check_limits(policy.meta, mission.limits)
        except PolicyFileError as exc:
            raise PolicyFileError(f"{where}: {exc}") from exc


def load_checked_policy(path: str | Path, mission: Mission | None,
                        task: str = "keep") -> Policy:
    """Load the policy at ``path`` (as ``load_policy``) and :func:`check_policy` it; every
    failure is one PolicyFileError line."""
    where = path if str(path).endswith(".onnx") else resolve_policy_dir(path, task)
    try:
        if not str(path).endswith(".onnx"):
            check_meta(read_meta(where), where)
        policy = load_policy(path, task)
    except PolicyFileError:
        raise
    except (OSError, KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
        raise PolicyFileError(f"{where}: not a loadable policy ({type(exc).__name__}: "
                              f"{_short(str(exc))})") from exc
    check_policy(policy, mission, where)
    return policy
