"""Write a trained actor as a framework-neutral policy folder (see ``policy_runtime``)."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from leader_brain.learning.networks import ACT_DIM, GaussianActor, actor_arrays
from leader_brain.runtime.observation import FOLLOWER_FEATURES, LEADER_FEATURES, OBS_DIM
from leader_brain.runtime.policy import FORMAT_VERSION, META_FILE, WEIGHTS_FILE

OBS_LAYOUT = (
    f"leader({LEADER_FEATURES}) + 5 x follower({FOLLOWER_FEATURES}); "
    "see leader_brain.runtime.observation"
)
ACTION_LAYOUT = "6 UAVs (leader, followers 1..5) x (a_v, alpha_phi), normalized to [-1, 1]"


def config_hash(text: str) -> str:
    """Short stable hash of a resolved configuration text."""
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def save_policy(
    path: str | Path, actor: GaussianActor, action_scale: tuple[float, float],
    info: dict[str, Any],
) -> Path:
    """Write a PPO actor as ``weights.npz`` + ``policy.json`` into folder ``path``.

    ``info`` carries algo, task, config_hash, command and seed; layout fields are added here.
    """
    return save_policy_arrays(path, actor_arrays(actor), actor.arch, "clip", action_scale, info)


def save_policy_arrays(
    path: str | Path, arrays: dict[str, np.ndarray], arch: str, output: str,
    action_scale: tuple[float, float], info: dict[str, Any],
) -> Path:
    """Write any tanh-MLP actor's arrays as a policy folder (replaced atomically).

    ``output`` is how the last layer becomes an action: ``clip`` (Gaussian mean, PPO) or
    ``tanh`` (deterministic actors of TD3/DDPG).
    """
    out = Path(path)
    meta = {
        "format_version": FORMAT_VERSION, **info, "arch": arch, "output": output,
        "obs_dim": OBS_DIM, "act_dim": ACT_DIM, "leader_features": LEADER_FEATURES,
        "follower_features": FOLLOWER_FEATURES, "obs_layout": OBS_LAYOUT,
        "action_layout": ACTION_LAYOUT, "action_scale": [float(a) for a in action_scale],
        "activation": "tanh",
    }
    return write_policy_folder(out, arrays, meta)


def write_policy_folder(path: str | Path, arrays: dict[str, np.ndarray],
                        meta: dict[str, Any]) -> Path:
    """Write ``weights.npz`` + ``policy.json`` into folder ``path``, replaced atomically."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".policy-", dir=out.parent))
    # allow_pickle spelled out (savez's default) so the stubs know no array takes its name
    np.savez(tmp / WEIGHTS_FILE, allow_pickle=True, **arrays)
    (tmp / META_FILE).write_text(json.dumps(meta, indent=2) + "\n")
    if out.exists():
        old = out.with_name(out.name + ".old")
        os.replace(out, old)
        os.replace(tmp, out)
        for f in old.iterdir():
            f.unlink()
        old.rmdir()
    else:
        os.replace(tmp, out)
    return out
