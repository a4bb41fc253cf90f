"""Named training recipes for ``swarm train --preset NAME``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

TRAIN_RANDOMIZATION = (
    "randomization.sigma_xy_min_mps=0.5",
    "randomization.sigma_xy_max_mps=1.6",
    "randomization.wind_max_mps=2.5",
)
"""noise level and wind drawn per episode, so the policy holds up off the nominal level"""


@dataclass(frozen=True)
class Preset:
    """A full recipe: the CLI's own flags still override any of it."""

    algo: str
    task: str
    steps: int
    overrides: tuple[str, ...]
    ppo: tuple[tuple[str, Any], ...]
    """PPOConfig fields as (name, value) pairs"""


PRESETS = {
    "default-policy": Preset(
        algo="ppo-exp", task="keep", steps=3_000_000, overrides=TRAIN_RANDOMIZATION,
        # Larger rollouts and a slower actor learn later than PPOConfig's defaults but settle
        # higher and hold up better off-distribution (README, "Results").
        ppo=(("num_envs", 128), ("n_steps", 64), ("minibatch_size", 2048), ("epochs", 8),
             ("lr_actor", 3e-4)),
    ),
    # The change and obstacle tasks: PPO-Exp learns corrections on top of the task's classical
    # baseline (--controller slot), which flies the task; alone it did not learn either task
    # within the budget (README, "Results").
    "change-policy": Preset(
        algo="ppo-exp", task="change", steps=1_000_000, overrides=(),
        # A tenth of the limits, not 0.3: while the column forms, links cross d_com and the
        # firmware needs about 1.5 s to re-learn a downlink route (setpoint failsafe), which the
        # env does not model; 0.3's corrections moved links across d_com and back on 2 of 10
        # SITL seeds and broke the chain there (README, "Change and obstacle").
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
