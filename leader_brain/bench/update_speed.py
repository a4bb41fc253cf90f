"""Our PPO update against Stable-Baselines3's on the same recipe: time per sample, same run.

Both sides update from one collected rollout of the same size with the same networks
(``leader_brain.learning.sb3_recipe``), epochs and minibatch size, on one torch thread; each
update is timed alone (no rollout), repeated and interleaved ours / SB3 / ours-clip so a
change in the machine's load falls on every side alike. The figure is seconds per
(sample x epoch), the median over the repeats, in two clocks: the process's CPU time, which
counts only the work done and so holds on a shared machine where other jobs take the cores
in turns (the ratios are taken from it), and wall time beside it.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import torch

from leader_brain.learning.config import PPOConfig
from leader_brain.learning.ppo import PPO

SIDES = ("exp", "clip", "sb3")


def _time(fn: Callable[[], Any]) -> tuple[float, float]:
    """(CPU seconds, wall seconds) of one call."""
    c0, w0 = time.process_time(), time.perf_counter()
    fn()
    return time.process_time() - c0, time.perf_counter() - w0


def _median(values: list[float]) -> float:
    return sorted(values)[len(values) // 2]


def update_speed(cfg: PPOConfig, repeats: int, seed: int) -> dict[str, Any]:
    """Median seconds per sample-epoch of our PPO-Exp update, our PPO-Clip update and SB3
    PPO's ``train()`` on ``cfg``'s recipe, and the ratios ours / SB3 (CPU time)."""
    from leader_brain.learning.envs import FormationVectorEnv
    from leader_brain.learning.sb3_recipe import recipe_ppo

    threads = torch.get_num_threads()
    # CPU time is the work only while one thread does it; both sides get the same one.
    torch.set_num_threads(1)
    try:
        exp_cfg = dataclasses.replace(cfg, algo="ppo-exp", residual="")
        clip_cfg = dataclasses.replace(exp_cfg, algo="ppo-clip")
        ours = {name: PPO(c, FormationVectorEnv(num_envs=c.num_envs, task="keep"), seed)
                for name, c in (("exp", exp_cfg), ("clip", clip_cfg))}
        for agent in ours.values():
            agent.collect()
            agent.update()  # warm-up: first-call allocations
        model, norm_update = recipe_ppo(clip_cfg, "keep", seed)
        model.learn(clip_cfg.rollout_size, callback=norm_update)  # one rollout, one train()
        run = {"exp": ours["exp"].update, "sb3": model.train, "clip": ours["clip"].update}
        cpu: dict[str, list[float]] = {k: [] for k in SIDES}
        wall: dict[str, list[float]] = {k: [] for k in SIDES}
        for _ in range(repeats):
            for side, fn in run.items():
                c, w = _time(fn)
                cpu[side].append(c)
                wall[side].append(w)
    finally:
        torch.set_num_threads(threads)
    work = cfg.rollout_size * cfg.epochs
    per = {k: _median(v) / work for k, v in cpu.items()}
    per_wall = {k: _median(v) / work for k, v in wall.items()}
    return {
        "update_repeats": repeats,
        "update_clock": "process CPU time, one torch thread",
        "ours_exp_update_s_per_sample": per["exp"],
        "ours_clip_update_s_per_sample": per["clip"],
        "sb3_update_s_per_sample": per["sb3"],
        "ours_exp_update_wall_s_per_sample": per_wall["exp"],
        "ours_clip_update_wall_s_per_sample": per_wall["clip"],
        "sb3_update_wall_s_per_sample": per_wall["sb3"],
        # <= 1: our update costs no more per sample than SB3's on the same recipe.
        "update_per_sample_ratio": per["exp"] / per["sb3"],
        "update_per_sample_ratio_clip": per["clip"] / per["sb3"],
        "update_per_sample_wall_ratio": per_wall["exp"] / per_wall["sb3"],
    }


def format_update_speed(r: dict[str, Any]) -> list[str]:
    """The printout's line for :func:`update_speed` (none if it did not run)."""
    if "update_per_sample_ratio" not in r:
        return []
    return [f"update per sample (CPU time, one thread), same recipe and networks: ours PPO-Exp "
            f"{1e6 * r['ours_exp_update_s_per_sample']:.1f} us, PPO-Clip "
            f"{1e6 * r['ours_clip_update_s_per_sample']:.1f} us, SB3 "
            f"{1e6 * r['sb3_update_s_per_sample']:.1f} us; ratio "
            f"{r['update_per_sample_ratio']:.2f} (PPO-Clip {r['update_per_sample_ratio_clip']:.2f}"
            f"; wall {r['update_per_sample_wall_ratio']:.2f})"]
