"""A policy folder with random weights, for the tests of the runtimes and the export."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from leader_brain.learning.networks import GaussianActor, actor_arrays
from leader_brain.learning.policy_file import save_policy_arrays
from leader_brain.runtime.observation import OBS_DIM

INFO = {"algo": "ppo-exp", "task": "keep", "comm_variant": "protocol", "seed": 7,
        "config_hash": "0123456789abcdef", "command": "x"}


def random_policy_dir(tmp_path: Path, arch: str, output: str,
                      hidden: tuple[int, ...] = (32, 16), seed: int = 0) -> Path:
    """A saved policy of ``arch`` and ``output`` with random weights and normalizer."""
    torch.manual_seed(seed)
    actor = GaussianActor(arch, hidden, -0.5)
    with torch.no_grad():  # weights large enough that both clips are exercised
        for p in actor.parameters():
            p.add_(0.5 * torch.randn_like(p))
    actor.norm.update(np.random.default_rng(seed).normal(0.5, 2.0, (500, OBS_DIM)))
    name = f"{arch}-{'x'.join(map(str, hidden))}-{output}"
    return save_policy_arrays(tmp_path / name, actor_arrays(actor), arch, output, (1.5, 0.5),
                              INFO)
