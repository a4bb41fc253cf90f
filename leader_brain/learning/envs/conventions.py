"""Gymnasium 1.x vector-env conventions the formation vector envs share.

What Gymnasium's own code expects, read in Gymnasium 1.4's sources:

* ``gymnasium/vector/vector_env.py``: ``AutoresetMode`` (NEXT_STEP, SAME_STEP, DISABLED) is
  declared in ``metadata["autoreset_mode"]``; ``VectorObservationWrapper`` (so the vector
  ``NormalizeObservation``) accepts only NEXT_STEP or DISABLED. ``VectorEnv._add_info`` pairs
  every info key with a boolean ``_key`` array saying which sub-envs carry it.
* ``gymnasium/vector/sync_vector_env.py``: ``reset`` takes ``seed`` as None, one int or a list
  of ``num_envs`` entries (int or None), and ``options["reset_mask"]`` (a bool array of shape
  ``(num_envs,)`` with at least one True) resets only those sub-envs. In SAME_STEP, a finished
  sub-env's last observation and info go to ``final_obs`` / ``final_info`` with their masks.
* ``gymnasium/wrappers/vector/dict_info_to_list.py``: ``DictInfoToList`` gives sub-env ``i``
  a key only where its ``_key`` mask is True (every sub-env when the mask is missing).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeGuard

import numpy as np
from gymnasium.vector import AutoresetMode

SeedArg = int | Sequence[int | None] | None
"""what ``reset(seed=)`` accepts: None, one int, or one entry (int or None) per sub-env"""


def autoreset_mode_of(value: AutoresetMode | str) -> AutoresetMode:
    """``value`` as an AutoresetMode (the enum or its value, e.g. ``"NextStep"``)."""
    if isinstance(value, AutoresetMode):
        return value
    try:
        return AutoresetMode(value)
    except ValueError:
        names = ", ".join(f"{m.name} ({m.value!r})" for m in AutoresetMode)
        raise ValueError(f"autoreset_mode: unknown {value!r}; expected one of {names}") from None


def normalize_seed(seed: SeedArg, num_envs: int) -> int | list[int | None] | None:
    """``seed`` checked: None, one int >= 0, or a list of ``num_envs`` entries (int >= 0 or
    None), with a one-line error naming what was given otherwise."""
    if seed is None:
        return None
    if _is_seed_int(seed):
        if int(seed) < 0:
            raise ValueError(f"seed: must be >= 0, got {seed}")
        return int(seed)
    if isinstance(seed, str | bytes) or not isinstance(seed, Sequence | np.ndarray):
        raise TypeError(f"seed: expected None, an int or a list of {num_envs} ints, got {seed!r}")
    seeds = list(seed)
    if len(seeds) != num_envs:
        raise ValueError(f"seed: a list of seeds needs one per sub-env (num_envs={num_envs}), "
                         f"got {len(seeds)}: {seeds!r}")
    for s in seeds:
        if s is not None and not (_is_seed_int(s) and int(s) >= 0):
            raise ValueError(f"seed: every entry must be an int >= 0 or None, got {s!r} in "
                             f"{seeds!r}")
    return [None if s is None else int(s) for s in seeds]


def _is_seed_int(value: object) -> TypeGuard[int | np.integer[Any]]:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def reset_mask_of(options: dict[str, Any] | None, num_envs: int) -> np.ndarray | None:
    """``options["reset_mask"]`` checked as Gymnasium's SyncVectorEnv checks it, or None."""
    if not options or "reset_mask" not in options:
        return None
    mask = options["reset_mask"]
    if not isinstance(mask, np.ndarray):
        raise TypeError(f"options['reset_mask']: must be a numpy array, got {type(mask).__name__}")
    if mask.shape != (num_envs,):
        raise ValueError(f"options['reset_mask']: must have shape ({num_envs},), got {mask.shape}")
    if mask.dtype != np.bool_:
        raise TypeError(f"options['reset_mask']: must have dtype bool, got {mask.dtype}")
    if not mask.any():
        raise ValueError("options['reset_mask']: needs at least one True")
    return mask


def with_masks(values: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """``values`` and, for each key, its ``_key`` mask (a copy of ``mask`` per key, as
    ``VectorEnv._add_info`` gives each key its own array)."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        out[key] = value
        out[f"_{key}"] = mask.copy()
    return out


def require_same_step(env: Any, who: str) -> None:
    """Refuse an env that does not autoreset in the same step (``who`` reads ``final_obs``
    to bootstrap truncations, which only SAME_STEP gives)."""
    mode = getattr(env, "metadata", {}).get("autoreset_mode")
    if mode is not AutoresetMode.SAME_STEP:
        raise ValueError(f"{who} needs a vector env with autoreset_mode SAME_STEP, got "
                         f"{getattr(mode, 'name', mode)}; build it with "
                         "autoreset_mode=AutoresetMode.SAME_STEP")
