"""``swarm bench train``: our PPO against Stable-Baselines3 PPO on the keep task, same run.

Two comparisons:

* **like for like** -- our PPO-Clip on the native vector env against SB3 PPO on the same
  env through ``DummyVecEnv`` (one ``FormationEnv`` per slot), with the same network
  (tanh MLP), env count, rollout length, epochs, minibatch size and step budget. With equal
  gradient work the ratio of env-steps/s measures overhead; each side reports how its time
  splits between rollout and update.
* **time to quality** -- wall-clock training time until the deterministic policy reaches
  95 % success on held-out evaluation seeds: our PPO-Exp with its shipped defaults against
  SB3 PPO with its own defaults (one env, n_steps 2048, batch 64, 10 epochs, lr 3e-4) and
  the same network size. Both get the same wall-clock cap; evaluation time is not counted.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from leader_brain.learning.config import PPOConfig
from leader_brain.learning.core import FormationCore, scale_actions
from leader_brain.learning.evaluate import evaluate
from leader_brain.learning.ppo import PPO
from leader_brain.runtime.observation import build_observation
from leader_brain.runtime.view import LeaderView
from swarm_sitl.config import load_scenario

EVAL_SEED = 50_000
"""held-out evaluation seeds: training seeds are small integers"""
TARGET_SUCCESS = 0.95


def _check(args: argparse.Namespace) -> tuple[int, float]:
    steps = args.steps if args.steps is not None else (131_072 if args.full else 16_384)
    cap_s = args.cap_s if args.cap_s is not None else (900.0 if args.full else 120.0)
    if steps < 2048:
        raise ValueError(f"--steps must be >= 2048 (one rollout), got {steps}")
    if cap_s <= 0 or args.eval_episodes < 1:
        raise ValueError("--cap-s must be > 0 and --eval-episodes >= 1")
    return steps, cap_s


def _success(act_obs: Callable[[np.ndarray], np.ndarray], episodes: int) -> float:
    """Deterministic success rate on the held-out seeds (default keep scenario)."""
    def act(view: LeaderView, core: FormationCore) -> np.ndarray:
        return scale_actions(act_obs(build_observation(view, core.mission)), core)

    return evaluate(act, load_scenario("keep"), episodes, EVAL_SEED).stats["success_rate"]


def _ours_act(agent: PPO) -> Callable[[np.ndarray], np.ndarray]:
    return lambda obs: agent.actor.act_deterministic(torch.from_numpy(obs)).numpy()


def _sb3_ppo(num_envs: int, like: PPOConfig | None, seed: int) -> Any:
    from stable_baselines3 import PPO as SB3PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from leader_brain.learning.envs import FormationEnv

    venv = DummyVecEnv([lambda: FormationEnv(task="keep") for _ in range(num_envs)])
    policy_kwargs = {"net_arch": {"pi": [64, 64], "vf": [64, 64]},
                     "activation_fn": torch.nn.Tanh}
    kw: dict[str, Any] = {}
    if like is not None:
        kw = {"n_steps": like.n_steps, "batch_size": like.minibatch_size,
              "n_epochs": like.epochs, "learning_rate": like.lr_actor, "gamma": like.gamma,
              "gae_lambda": like.gae_lambda, "clip_range": like.eps_init,
              "max_grad_norm": like.max_grad_norm, "ent_coef": like.entropy_coef}
    return SB3PPO("MlpPolicy", venv, policy_kwargs=policy_kwargs, seed=seed, device="cpu",
                  verbose=0, **kw)


class _Timer:
    """SB3 callback that splits wall time into rollout and update, and can stop early."""

    def __new__(cls, *args: Any, **kwargs: Any) -> Any:
        from stable_baselines3.common.callbacks import BaseCallback

        class Timer(BaseCallback):
            def __init__(self, check: Callable[[Any], bool] | None = None) -> None:
                super().__init__()
                self.rollout_s = 0.0
                self.update_s = 0.0
                self.check = check
                self.mark = time.perf_counter()
                self.stop = False

            def _on_rollout_start(self) -> None:
                now = time.perf_counter()
                self.update_s += now - self.mark
                self.mark = now

            def _on_rollout_end(self) -> None:
                now = time.perf_counter()
                self.rollout_s += now - self.mark
                if self.check is not None and self.check(self.model):
                    self.stop = True
                self.mark = time.perf_counter()

            def _on_step(self) -> bool:
                return not self.stop

        return Timer(*args, **kwargs)


def like_for_like(steps: int, seed: int) -> dict[str, Any]:
    """Our PPO-Clip vs SB3 PPO with identical sizes: steps/s and the time split."""
    from leader_brain.learning.envs import FormationVectorEnv

    cfg = PPOConfig(algo="ppo-clip", arch="mlp", hidden=(64, 64), num_envs=16, n_steps=128,
                    epochs=10, minibatch_size=512, lr_actor=3e-4)
    agent = PPO(cfg, FormationVectorEnv(num_envs=cfg.num_envs, task="keep"), seed)
    roll_s = upd_s = 0.0
    while agent.env_steps < steps:
        t0 = time.perf_counter()
        agent.collect()
        t1 = time.perf_counter()
        agent.update()
        roll_s += t1 - t0
        upd_s += time.perf_counter() - t1
    ours_total = roll_s + upd_s
    model = _sb3_ppo(cfg.num_envs, cfg, seed)
    timer = _Timer()
    t0 = time.perf_counter()
    model.learn(agent.env_steps, callback=timer)
    sb3_total = time.perf_counter() - t0
    timer.update_s += time.perf_counter() - timer.mark
    return {
        "like_for_like_steps": agent.env_steps,
        "like_for_like_config": {"num_envs": cfg.num_envs, "n_steps": cfg.n_steps,
                                 "epochs": cfg.epochs, "minibatch_size": cfg.minibatch_size,
                                 "hidden": list(cfg.hidden)},
        "ours_steps_per_s": agent.env_steps / ours_total,
        "sb3_steps_per_s": model.num_timesteps / sb3_total,
        "like_for_like_ratio": (agent.env_steps / ours_total) / (model.num_timesteps / sb3_total),
        "ours_rollout_s": roll_s, "ours_update_s": upd_s,
        "sb3_rollout_s": timer.rollout_s, "sb3_update_s": timer.update_s,
    }


def time_to_quality(cap_s: float, episodes: int, seed: int) -> dict[str, Any]:
    """Wall time (eval excluded) to 95 % held-out success: our PPO-Exp vs SB3 PPO defaults."""
    from leader_brain.learning.envs import FormationVectorEnv

    cfg = PPOConfig()
    agent = PPO(cfg, FormationVectorEnv(num_envs=cfg.num_envs, task="keep"), seed)
    train_s, ours_t95, ours_best, next_check = 0.0, None, 0.0, 0
    while train_s < cap_s and ours_t95 is None:
        t0 = time.perf_counter()
        agent.collect()
        agent.update()
        train_s += time.perf_counter() - t0
        if agent.updates >= next_check:  # check every 10 updates (~20k steps)
            next_check = agent.updates + 10
            succ = _success(_ours_act(agent), episodes)
            ours_best = max(ours_best, succ)
            if succ >= TARGET_SUCCESS:
                ours_t95 = train_s
    ours_steps = agent.env_steps

    state = {"train_s": 0.0, "best": 0.0, "t95": None, "mark": time.perf_counter(),
             "next": 0}

    def check(model: Any) -> bool:
        # Called after each SB3 rollout; evaluation time is excluded from train_s.
        state["train_s"] += time.perf_counter() - state["mark"]
        if model.num_timesteps >= state["next"]:
            state["next"] = model.num_timesteps + 20_000
            succ = _success(lambda obs: model.predict(obs, deterministic=True)[0], episodes)
            state["best"] = max(state["best"], succ)
            if succ >= TARGET_SUCCESS:
                state["t95"] = state["train_s"]
        state["mark"] = time.perf_counter()
        return state["t95"] is not None or state["train_s"] >= cap_s

    model = _sb3_ppo(1, None, seed)
    timer = _Timer(check)
    model.learn(10**12, callback=timer)
    sb3_t95 = state["t95"]
    if ours_t95 is None:
        ratio, bound = None, False
    elif sb3_t95 is None:
        ratio, bound = cap_s / ours_t95, True
    else:
        ratio, bound = sb3_t95 / ours_t95, False
    return {
        "cap_s": cap_s, "eval_episodes": episodes, "eval_seed": EVAL_SEED,
        "ours_time_to_95_s": ours_t95, "ours_best_success": ours_best,
        "ours_steps": ours_steps, "sb3_time_to_95_s": sb3_t95,
        "sb3_best_success": state["best"], "sb3_steps": model.num_timesteps,
        "time_to_quality_ratio": ratio, "time_to_quality_ratio_is_lower_bound": bound,
    }


def run_bench_train(args: argparse.Namespace) -> dict[str, Any]:
    """Both comparisons; keys documented in the module docstring and the README."""
    steps, cap_s = _check(args)
    torch.set_num_threads(1)
    out: dict[str, Any] = {"full": bool(args.full)}
    out.update(like_for_like(steps, args.seed))
    out.update(time_to_quality(cap_s, args.eval_episodes, args.seed))
    return out
