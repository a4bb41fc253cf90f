"""The torch-free policy runtime: load a policy folder and run its actor in numpy.

A policy folder holds ``weights.npz`` (actor layers, observation normalizer, log std) and
``policy.json`` (algo, task, architecture, observation/action layout, action scale, training
command, seed, config hash). This module imports only numpy and the standard library so the
leader process can fly a policy without torch; ``leader_brain.learning.policy_file`` writes
the folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from follower_firmware.policy_file import (
    META_FILE,
    NORM_CLIP,
    NORM_EPS,
    WEIGHTS_FILE,
    read_meta_file,
    read_weights,
)
from leader_brain.runtime.folded import (
    FoldedActor,
    OneObservation,
    fold_actor,
    forward,
    normalize,
)
from leader_brain.runtime.policy_meta import (
    DEFAULT_COMM_VARIANT,
    FORMAT_VERSION,
    PolicyFileError,
    check_fits,
    check_format,
    check_layout,
    check_limits,
)

__all__ = ["DEFAULT_COMM_VARIANT", "FORMAT_VERSION", "META_FILE", "NORM_CLIP", "NORM_EPS",
           "ONNX_SUFFIX", "NumpyPolicy", "Policy", "PolicyFileError", "WEIGHTS_FILE",
           "check_fits", "check_format", "check_layout", "check_limits", "load_npz_policy",
           "load_policy", "read_meta", "resolve_policy_dir", "shipped_policy_dir"]

SHIPPED_DIR = Path(__file__).resolve().parent / "policies"
"""the shipped policies, one folder per task: ``--policy default`` is the scenario task's"""


ONNX_SUFFIX = ".onnx"
"""a policy path ending so is an ONNX file (``leader_brain.runtime.onnx_policy``)"""


class Policy(Protocol):
    """What a pilot needs of a policy, whatever runs it (numpy or onnxruntime)."""

    meta: dict[str, Any]

    def act(self, obs: np.ndarray) -> NDArray[np.float32]:
        """Normalized actions ``(N, 12)`` in [-1, 1] for observations ``(N, OBS_DIM)``."""
        ...

    def act_physical(self, obs: np.ndarray) -> NDArray[np.float64]:
        """Physical actions ``(N, 6, 2)``: ``(a_v_mps2, alpha_phi_radps2)`` per UAV."""
        ...


class NumpyPolicy:
    """A deterministic actor: ``act(obs (N, obs_dim) float32) -> (N, 12)`` in [-1, 1].

    The layers are folded at load (``leader_brain.runtime.folded``); a single observation,
    the leader's one call per decision, runs in buffers made at load, so one policy object
    serves one thread.
    """

    def __init__(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.meta = meta
        self.arch: str = meta["arch"]
        self.output: str = meta.get("output", "clip")
        self.obs_dim: int = int(meta["obs_dim"])
        self.act_dim: int = int(meta["act_dim"])
        self.leader_features: int = int(meta["leader_features"])
        self.follower_features: int = int(meta["follower_features"])
        self._arrays = {k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}
        # Files carry their normalizer's constants; older ones used these very defaults.
        self.norm_clip = float(meta.get("norm_clip", NORM_CLIP))
        self._net = fold_actor(self._arrays, meta)
        self._one = OneObservation(self._net)
        # 2-D like the action: a single observation's product needs no broadcasting
        self._scale = np.tile(self.action_scale, self.act_dim // 2)[None]
        self._neg1, self._pos1 = np.array(-1.0, np.float32), np.array(1.0, np.float32)

    @property
    def action_scale(self) -> NDArray[np.float64]:
        """Physical bound per UAV component ``(a_v_max_mps2, alpha_phi_max_radps2)``."""
        return np.asarray(self.meta["action_scale"], dtype=np.float64)

    @property
    def arrays(self) -> dict[str, NDArray[np.float32]]:
        """The actor's arrays as loaded (float32), e.g. to export them in another format."""
        return dict(self._arrays)

    @property
    def folded(self) -> FoldedActor:
        """The actor's layers folded for speed (what both runtimes compute)."""
        return self._net

    def act(self, obs: np.ndarray) -> NDArray[np.float32]:
        """Normalized actions ``(N, act_dim)`` in [-1, 1] for observations ``(N, obs_dim)``."""
        obs = np.asarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"observation must be (N, {self.obs_dim}), got {obs.shape}")
        if obs.shape[0] == 1:
            out = self._one(obs)
        else:
            out = forward(self._net, normalize(self._net, obs))
        if self.output == "tanh":
            out = np.tanh(out)
        actions: NDArray[np.float32] = np.minimum(np.maximum(out, self._neg1), self._pos1)
        return actions

    def act_physical(self, obs: np.ndarray) -> NDArray[np.float64]:
        """Physical actions ``(N, 6, 2)``: ``(a_v_mps2, alpha_phi_radps2)`` per UAV."""
        # widened first, then scaled in place: the same numbers as the mixed float32 * float64
        # product, which costs ~0.7 us more on one observation
        a: NDArray[np.float64] = self.act(obs).astype(np.float64)
        a *= self._scale
        return a.reshape(a.shape[0], -1, 2)


def shipped_policy_dir(task: str) -> Path:
    """Where the shipped policy of ``task`` lives (it may not exist)."""
    return SHIPPED_DIR / task


def resolve_policy_dir(path: str | Path, task: str = "keep") -> Path:
    """``default`` names the shipped policy of ``task``; a run folder resolves to its
    ``policy/``."""
    if str(path) == "default":
        d = shipped_policy_dir(task)
        if not (d / META_FILE).exists():
            raise PolicyFileError(f"no policy is shipped for task {task!r}; train one "
                                  f"(swarm train --task {task}) or fly --controller slot")
        return d
    p = Path(path)
    if (p / "policy" / META_FILE).exists():
        return p / "policy"
    return p


def read_meta(path: str | Path, task: str = "keep") -> dict[str, Any]:
    """The metadata of a policy folder (``policy.json``) or ONNX file; ``default`` is
    ``task``'s."""
    if str(path).endswith(ONNX_SUFFIX):
        from leader_brain.runtime.onnx_policy import read_onnx_meta
        return read_onnx_meta(Path(path))
    return read_meta_file(resolve_policy_dir(path, task))


def load_policy(path: str | Path, task: str = "keep") -> Policy:
    """Load a policy folder, a run folder, ``default`` (``task``'s shipped policy), or an
    ``.onnx`` file (which needs onnxruntime, the ``[deploy]`` extra)."""
    if str(path).endswith(ONNX_SUFFIX):
        # onnxruntime is optional: only an ONNX policy needs it, and only when it is loaded
        from leader_brain.runtime.onnx_policy import load_onnx_policy
        return load_onnx_policy(Path(path))
    return load_npz_policy(path, task)


def load_npz_policy(path: str | Path, task: str = "keep") -> NumpyPolicy:
    """Load a policy folder (``weights.npz`` + ``policy.json``) run in numpy."""
    d = resolve_policy_dir(path, task)
    meta = read_meta(d)
    arrays = read_weights(d)
    missing = {"norm.mean", "norm.var"} - set(arrays)
    if missing:
        raise PolicyFileError(f"{d / WEIGHTS_FILE}: missing arrays {sorted(missing)}")
    check_layout(meta, d)
    return NumpyPolicy(arrays, meta)
