"""Our PPO update against Stable-Baselines3's on the same recipe: time per sample, same run.

Both sides update from one collected rollout of the same size with the same networks
(``leader_brain.learning.sb3_recipe``), epochs and minibatch size; each update is timed
alone (no rollout), repeated and interleaved ours / SB3 / ours-clip so a change in the
machine's load falls on every side alike. The figure is seconds per (sample x epoch).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

from leader_brain.learning.config import PPOConfig
from leader_brain.learning.ppo import PPO


def _time(fn: Any) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def update_speed(cfg: PPOConfig, repeats: int, seed: int) -> dict[str, Any]:
    """Median seconds per sample-epoch of our PPO-Exp update, our PPO-Clip update and SB3
    PPO's ``train()`` on ``cfg``'s recipe, and the ratios ours / SB3."""
    from leader_brain.learning.envs import FormationVectorEnv
    from leader_brain.learning.sb3_recipe import recipe_ppo

    exp_cfg = dataclasses.replace(cfg, algo="ppo-exp", residual="")
    clip_cfg = dataclasses.replace(exp_cfg, algo="ppo-clip")
    ours = {name: PPO(c, FormationVectorEnv(num_envs=c.num_envs, task="keep"), seed)
            for name, c in (("exp", exp_cfg), ("clip", clip_cfg))}
    for agent in ours.values():
        agent.collect()
        agent.update()  # warm-up: first-call allocations
    model, norm_update = recipe_ppo(clip_cfg, "keep", seed)
    model.learn(clip_cfg.rollout_size, callback=norm_update)  # one rollout, one train()
    times: dict[str, list[float]] = {"exp": [], "clip": [], "sb3": []}
    for _ in range(repeats):
        times["exp"].append(_time(ours["exp"].update))
        times["sb3"].append(_time(model.train))
        times["clip"].append(_time(ours["clip"].update))
    work = cfg.rollout_size * cfg.epochs
    per = {k: sorted(v)[len(v) // 2] / work for k, v in times.items()}
    return {
        "update_repeats": repeats,
        "ours_exp_update_s_per_sample": per["exp"],
        "ours_clip_update_s_per_sample": per["clip"],
        "sb3_update_s_per_sample": per["sb3"],
        # <= 1: our update costs no more per sample than SB3's on the same recipe.
        "update_per_sample_ratio": per["exp"] / per["sb3"],
        "update_per_sample_ratio_clip": per["clip"] / per["sb3"],
    }
