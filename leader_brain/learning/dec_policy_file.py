"""Writing a trained dec actor as a policy folder, and checking a folder against torch.

The folder format and its numpy runtime are ``follower_firmware.dec_actor``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from follower_firmware.dec_actor import DecPolicy, dec_meta
from follower_firmware.local_observation import LOCAL_OBS_DIM
from follower_firmware.policy_file import NORM_EPS
from leader_brain.learning.ma_eval import DecActFn
from leader_brain.learning.mappo import DecActor
from leader_brain.learning.policy_file import write_policy_folder


def torch_act(actor: DecActor) -> DecActFn:
    """The deterministic torch actor as an act function."""
    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            out: np.ndarray = actor.act_deterministic(
                torch.from_numpy(np.asarray(obs, np.float32))).numpy()
        return out
    return act


def dec_arrays(actor: DecActor) -> dict[str, np.ndarray]:
    """Every array the numpy runtime (``follower_firmware.dec_actor``) needs."""
    out = {"norm.mean": actor.norm.mean.float().numpy().copy(),
           "norm.var": actor.norm.var.float().numpy().copy(),
           "log_std": actor.log_std.detach().numpy().copy()}
    for k, body in enumerate(actor.bodies):
        for i, lin in enumerate(m for m in body.children() if isinstance(m, torch.nn.Linear)):
            out[f"actor.{k}.{i}.w"] = lin.weight.detach().numpy().copy()
            out[f"actor.{k}.{i}.b"] = lin.bias.detach().numpy().copy()
    return out


def save_dec_policy(path: Path, actor: DecActor, action_scale: tuple[float, float],
                    info: dict[str, Any]) -> Path:
    """Write a dec actor as a policy folder (``"kind": "dec"``), replaced atomically."""
    return write_policy_folder(path, dec_arrays(actor),
                               dec_meta(info, actor.shared, action_scale))


def dec_actor_from_arrays(policy: DecPolicy) -> DecActor:
    """The torch actor holding a loaded dec policy's arrays (the inverse of
    :func:`dec_arrays`)."""
    first = policy.layers[0]
    hidden = tuple(int(w.shape[1]) for w, _ in first[:-1])
    actor = DecActor(policy.shared, hidden, 0.0)
    with torch.no_grad():
        actor.norm.mean.copy_(torch.as_tensor(policy.mean, dtype=torch.float64))
        var = policy.std.astype(np.float64) ** 2 - NORM_EPS
        actor.norm.var.copy_(torch.as_tensor(var))
        for body, layers in zip(actor.bodies, policy.layers, strict=True):
            linears = [m for m in body.children() if isinstance(m, torch.nn.Linear)]
            for lin, (w, b) in zip(linears, layers, strict=True):
                lin.weight.copy_(torch.from_numpy(w.T.copy()))
                lin.bias.copy_(torch.from_numpy(b.copy()))
    return actor


def dec_parity(policy: DecPolicy, samples: int = 256, seed: int = 0) -> float:
    """Max |action difference| between the numpy runtime and the torch actor on random
    observations (a check that the file flies as trained)."""
    obs = np.random.default_rng(seed).normal(0.0, 2.0, (samples, 6, LOCAL_OBS_DIM))
    obs = obs.astype(np.float32)
    want = torch_act(dec_actor_from_arrays(policy))(obs)
    return float(np.abs(policy.act(obs) - want).max())
