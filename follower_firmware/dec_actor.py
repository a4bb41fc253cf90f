"""The torch-free runtime of a decentralized policy (``ppo-exp-dec``, ``ippo``): numpy only.

A dec policy folder holds ``weights.npz`` and ``policy.json`` like a centralized one, with
``"kind": "dec"``: one tanh MLP per actor (``actor.<k>.<i>.{w,b}``; one actor shared by the
six UAVs, or six), the local observation's normalizer and the action scale. Each UAV runs
its own actor on its own observation (``follower_firmware.local_observation``), so a
vehicle can fly its part alone (:meth:`DecPolicy.act_agent`): in SITL each follower's
vehicle process runs its own (``follower_firmware.dec_pilot``) and the leader process the
leader's. It lives with the firmware, which must not import the leader's runtime; the env,
``swarm eval`` and the leader load the same class. :func:`load_dec_policy` is the one place
a dec policy file is read and checked.

A residual dec policy (``policy.json`` ``residual`` ``"slot"``, with ``residual_scale`` and
``residual_leader`` as a centralized one records them; a file without ``residual`` flies
alone) corrects each UAV's own slot command: :meth:`DecPolicy.on_baseline` puts one agent's
action on it, wherever the agent flies.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from follower_firmware.local_observation import LOCAL_OBS_DIM
from follower_firmware.policy_file import (
    FORMAT_VERSION,
    META_FILE,
    NORM_CLIP,
    NORM_EPS,
    WEIGHTS_FILE,
    PolicyFileError,
    read_meta_file,
    read_weights,
)
from follower_firmware.residual import (
    DEC_BASELINES,
    ResidualSettings,
    on_baseline,
    residual_scales,
)
from follower_firmware.swarm import NUM_UAVS

DEC_KIND = "dec"


def is_dec_policy(path: str | Path) -> bool:
    """Whether ``path`` (a policy or run folder) holds a decentralized policy."""
    try:
        meta = read_meta_file(_folder(Path(path)))
    except PolicyFileError:
        return False  # not readable as one: the centralized check says what is wrong with it
    return meta.get("kind") == DEC_KIND


def _folder(p: Path) -> Path:
    return p / "policy" if (p / "policy" / META_FILE).exists() else p


class DecPolicy:
    """Six deterministic actors: ``act(obs (N, 6, LOCAL_OBS_DIM)) -> (N, 6, 2)`` in [-1, 1]."""

    def __init__(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.meta = meta
        self.shared = bool(meta["shared_actor"])
        count = 1 if self.shared else NUM_UAVS
        self.layers: list[list[tuple[NDArray[np.float32], NDArray[np.float32]]]] = []
        for k in range(count):
            n = sum(1 for key in arrays if key.startswith(f"actor.{k}.") and key.endswith(".w"))
            self.layers.append([(np.asarray(arrays[f"actor.{k}.{i}.w"], np.float32).T.copy(),
                                 np.asarray(arrays[f"actor.{k}.{i}.b"], np.float32))
                                for i in range(n)])
        self.mean = np.asarray(arrays["norm.mean"], np.float32)
        self.std = np.sqrt(np.asarray(arrays["norm.var"], np.float32) + np.float32(NORM_EPS))
        self.action_scale = np.asarray(meta["action_scale"], dtype=np.float64)
        self.residual = str(meta.get("residual") or "")
        """'' (the actors fly alone) or the baseline they correct (:data:`DEC_BASELINES`)"""
        self.residual_scale = float(meta.get("residual_scale", 1.0))
        self.residual_leader = bool(meta.get("residual_leader", True))
        self._scales = residual_scales(self.residual_scale, self.residual_leader)

    def residual_settings(self) -> ResidualSettings:
        """``residual``, ``residual_scale`` and ``residual_leader`` as keywords (of
        ``MultiAgentBatch`` and ``evaluate_dec``)."""
        return {"residual": self.residual, "residual_scale": self.residual_scale,
                "residual_leader": self.residual_leader}

    def on_baseline(self, agent: int, action: np.ndarray,
                    base: np.ndarray | None = None) -> NDArray[np.float64]:
        """UAV ``agent``'s normalized actions ``(N, 2)`` as physical ones, on its slot
        command ``base`` ``(N, 2)`` (physical) with a residual policy; ``base`` is needed
        exactly then."""
        if bool(self.residual) != (base is not None):
            raise ValueError(f"policy residual {self.residual!r}: a baseline command is "
                             f"{'needed' if self.residual else 'not used'}")
        out: NDArray[np.float64] = on_baseline(action, self.action_scale, base,
                                               self._scales[agent])
        return out

    def act_agent(self, agent: int, obs: np.ndarray) -> NDArray[np.float32]:
        """UAV ``agent``'s normalized actions ``(N, 2)`` for its observations ``(N, D)``."""
        x = np.asarray(obs, dtype=np.float32)
        if x.ndim != 2 or x.shape[1] != LOCAL_OBS_DIM:
            raise ValueError(f"observation must be (N, {LOCAL_OBS_DIM}), got {x.shape}")
        lim = np.float32(NORM_CLIP)
        x = np.minimum(np.maximum((x - self.mean) / self.std, -lim), lim)
        layers = self.layers[0 if self.shared else agent]
        for w, b in layers[:-1]:
            x = np.tanh(x @ w + b)
        w, b = layers[-1]
        out: NDArray[np.float32] = np.clip(x @ w + b, -1.0, 1.0)
        return out

    def act(self, obs: np.ndarray) -> NDArray[np.float32]:
        """Every UAV's normalized actions ``(N, 6, 2)`` for observations ``(N, 6, D)``."""
        o = np.asarray(obs, dtype=np.float32)
        if o.ndim != 3 or o.shape[1:] != (NUM_UAVS, LOCAL_OBS_DIM):
            raise ValueError(f"observations must be (N, {NUM_UAVS}, {LOCAL_OBS_DIM}), "
                             f"got {o.shape}")
        if self.shared:
            n = o.shape[0]
            return self.act_agent(0, o.reshape(n * NUM_UAVS, -1)).reshape(n, NUM_UAVS, 2)
        return np.stack([self.act_agent(i, o[:, i]) for i in range(NUM_UAVS)], axis=1)


def load_dec_policy(path: str | Path) -> DecPolicy:
    """Load and check a dec policy folder (or a run folder holding ``policy/``)."""
    d = _folder(Path(path))
    meta = read_meta_file(d)  # a JSON object of this format version, or one line saying why not
    if meta.get("kind") != DEC_KIND:
        raise PolicyFileError(f"{d}: not a decentralized policy (kind {meta.get('kind')!r})")
    if meta.get("obs_dim") != LOCAL_OBS_DIM:
        raise PolicyFileError(f"{d}: observes {meta.get('obs_dim')} floats, this build's "
                              f"local observation has {LOCAL_OBS_DIM}")
    residual = meta.get("residual") or ""
    if residual not in ("", *DEC_BASELINES):
        raise PolicyFileError(f"{d}: residual {residual!r}: a decentralized policy corrects "
                              f"the UAVs' own slot commands, one of {DEC_BASELINES}")
    scale = meta.get("residual_scale", 1.0)
    if not (isinstance(scale, int | float) and 0 < scale <= 1):
        raise PolicyFileError(f"{d}: residual_scale must be a number in (0, 1], got {scale!r}")
    if not isinstance(meta.get("residual_leader", True), bool):
        raise PolicyFileError(f"{d}: residual_leader must be true or false, got "
                              f"{meta['residual_leader']!r}")
    arrays = read_weights(d)
    missing = {"norm.mean", "norm.var", "actor.0.0.w"} - set(arrays)
    if missing:
        raise PolicyFileError(f"{d / WEIGHTS_FILE}: missing arrays {sorted(missing)}")
    return DecPolicy(arrays, meta)


def dec_meta(info: dict[str, Any], shared_actor: bool,
             action_scale: tuple[float, float]) -> dict[str, Any]:
    """``policy.json`` of a dec policy: ``info`` (algo, task, seed, and with a residual its
    ``residual``, ``residual_scale``, ``residual_leader``...) plus its layout."""
    return {"format_version": FORMAT_VERSION, **info, "kind": DEC_KIND,
            "shared_actor": shared_actor, "obs_dim": LOCAL_OBS_DIM, "act_dim": 2,
            "num_agents": NUM_UAVS, "obs_layout": "follower_firmware.local_observation",
            "action_layout": "per UAV (a_v, alpha_phi), normalized to [-1, 1]",
            "action_scale": [float(a) for a in action_scale], "activation": "tanh"}
