"""Named training recipes for ``swarm train --preset NAME``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

TRAIN_RANDOMIZATION = (
    "randomization.sigma_xy_min_mps=0.5",
    "randomization.sigma_xy_max_mps=2.0",
    "randomization.wind_max_mps=4.0",
    "randomization.start_heading_deg=45.0",
)
"""the keep envelope's noise level, wind (any direction) and start heading, drawn per
episode (``configs/robustness/keep.toml``)"""

COMM_VARIANTS = (
    ("comm.d_com_m=30.0",),
    ("comm.d_com_m=26.0", "comm.loss_prob=0.05"),
    ("comm.d_com_m=34.0", "comm.loss_prob=0.05"),
    ("comm.d_com_m=28.0", "comm.loss_prob=0.1"),
    ("comm.d_com_m=32.0", "comm.loss_prob=0.1"),
    ("comm.d_com_m=30.0", "comm.loss_prob=0.2"),
)
"""the envelope's radio range and loss, which the env fixes per scenario: one share of the
training envs each (``TrainSpec.variants``). Two more shares of heavy loss (26 m with 20 %,
30 m with 30 %) gained nothing over three seeds, and latency shares gained nothing at latency
and lost the lead at 20 % loss (docs/results.md, "Ablations of the keep recipe")"""


@dataclass(frozen=True)
class Preset:
    """A full recipe: the CLI's own flags still override any of it."""

    algo: str
    task: str
    steps: int
    overrides: tuple[str, ...]
    ppo: tuple[tuple[str, Any], ...]
    """PPOConfig fields as (name, value) pairs"""
    variants: tuple[tuple[str, ...], ...] = ()
    """scenario overrides per equal share of the training envs (``TrainSpec.variants``)"""


PRESETS = {
    # The keep task: PPO-Exp learns corrections to the followers' slot-controller commands
    # over the whole robustness envelope; alone it lost to slot in wind, noise and short
    # range, and correcting the leader too cost timeouts in crosswind (docs/results.md).
    "default-policy": Preset(
        algo="ppo-exp", task="keep", steps=1_000_000, overrides=TRAIN_RANDOMIZATION,
        ppo=(("num_envs", 128), ("n_steps", 64), ("minibatch_size", 2048), ("epochs", 8),
             ("lr_actor", 3e-4), ("residual", "slot"), ("residual_scale", 0.6),
             ("residual_leader", False)),
        variants=COMM_VARIANTS,
    ),
    # The change and obstacle tasks: PPO-Exp learns corrections on top of the task's classical
    # baseline (--controller slot), which flies the task; alone it did not learn either task
    # within the budget (docs/results.md).
    "change-policy": Preset(
        algo="ppo-exp", task="change", steps=1_000_000, overrides=(),
        # A tenth of the limits, not 0.3: while the column forms, links cross d_com and the
        # firmware needs about 1.5 s to re-learn a downlink route (setpoint failsafe), which the
        # env does not model; 0.3's corrections moved links across d_com and back on 2 of 10
        # SITL seeds and broke the chain there (docs/results.md, "Change and obstacle").
        ppo=(("num_envs", 128), ("n_steps", 64), ("minibatch_size", 2048), ("epochs", 8),
             ("lr_actor", 3e-4), ("residual", "slot"), ("residual_scale", 0.1)),
    ),
    "obstacle-policy": Preset(
        algo="ppo-exp", task="obstacle", steps=1_000_000, overrides=(),
        ppo=(("num_envs", 128), ("n_steps", 64), ("minibatch_size", 2048), ("epochs", 8),
             ("lr_actor", 3e-4), ("residual", "slot"), ("residual_scale", 0.3)),
    ),
}
"""``default-policy`` is what ``make policy`` trains and ships as ``--policy default`` on the
keep task; ``change-policy`` and ``obstacle-policy`` ship for their tasks"""
