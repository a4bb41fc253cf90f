"""``swarm bench train``: our PPO against Stable-Baselines3 PPO on the keep task, same run.

Three comparisons and a profile:

* **like for like** -- our PPO-Clip on the native vector env against SB3 PPO on the same
  env through ``DummyVecEnv`` (one ``FormationEnv`` per slot), with the same network
  (tanh MLP), env count, rollout length, epochs, minibatch size and step budget. With equal
  gradient work the ratio of env-steps/s measures overhead; each side reports how its time
  splits between rollout and update.
* **time to quality, our recipe** -- wall-clock training time until the deterministic policy
  reaches 95 % success on held-out evaluation seeds: our PPO-Exp with its shipped defaults
  against SB3 PPO configured with the same recipe (``leader_brain.learning.sb3_recipe``:
  our actor and critic networks and initial weights, our observation normalisation, our
  native env, env count, rollout, minibatch, epochs, learning rate, gamma, lambda, clip,
  reward scale). Both are checked after the same updates (1, 11, 21, ...).
* **time to quality, SB3 defaults** -- the same target for SB3 PPO with its own defaults (one
  env, n_steps 2048, batch 64, 10 epochs, lr 3e-4) and the same network size.

Every time-to-quality run gets the same wall-clock cap; evaluation time is not counted. A
side that does not reach 95 % within the cap has ``null`` time; the ratio is then ``null``
too, with its lower bound (cap / our time) and a flag. The **profile** runs a few of our
PPO-Exp updates under cProfile and splits rollout and update time by part (the fractions
are of cProfile's timings; the unprofiled rollout/update split is given beside them).
"""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from leader_brain.bench.train_workers import format_worker_scaling, worker_scaling
from leader_brain.bench.update_speed import format_update_speed, update_speed
from leader_brain.learning.config import PPOConfig
from leader_brain.learning.core import FormationCore, scale_actions
from leader_brain.learning.evaluate import evaluate
from leader_brain.learning.networks import GaussianActor, RunningNorm
from leader_brain.learning.ppo import PPO
from leader_brain.runtime.observation import build_observation
from leader_brain.runtime.view import LeaderView
from swarm_sitl.model.config import load_scenario

EVAL_SEED = 50_000
"""held-out evaluation seeds: training seeds are small integers"""
TARGET_SUCCESS = 0.95
PROFILE_UPDATES = 5
"""updates timed (and profiled) per phase"""
UPDATE_REPEATS = 7
"""updates timed per side for the update-per-sample comparison (the median is taken)"""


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

    return float(evaluate(act, load_scenario("keep"), episodes, EVAL_SEED).stats["success_rate"])


def _actor_act(actor: GaussianActor) -> Callable[[np.ndarray], np.ndarray]:
    return lambda obs: actor.act_deterministic(torch.from_numpy(obs)).numpy()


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


CHECK_EVERY = 10
"""updates between quality checks (the first check follows the first update)"""


def _ratio(peer_s: float | None, ours_s: float | None, cap_s: float
           ) -> tuple[float | None, float | None, bool]:
    """(peer / ours, its lower bound when the peer missed the cap, whether it is a bound)."""
    if ours_s is None:
        return None, None, False
    if peer_s is None:
        return None, cap_s / ours_s, True
    return peer_s / ours_s, None, False


def _ours_to_quality(cfg: PPOConfig, cap_s: float, episodes: int, seed: int
                     ) -> dict[str, Any]:
    from leader_brain.learning.envs import FormationVectorEnv

    agent = PPO(cfg, FormationVectorEnv(num_envs=cfg.num_envs, task="keep"), seed)
    train_s, t95, best = 0.0, None, 0.0
    while train_s < cap_s and t95 is None:
        t0 = time.perf_counter()
        agent.collect()
        agent.update()
        train_s += time.perf_counter() - t0
        if (agent.updates - 1) % CHECK_EVERY == 0:
            succ = _success(_actor_act(agent.actor), episodes)
            best = max(best, succ)
            if succ >= TARGET_SUCCESS:
                t95 = train_s
    return {"t95": t95, "best": best, "steps": agent.env_steps, "train_s": train_s}


def _sb3_recipe_to_quality(cfg: PPOConfig, cap_s: float, episodes: int, seed: int
                           ) -> dict[str, Any]:
    """SB3 PPO with our recipe, checked after the same updates as ours."""
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    from leader_brain.learning.sb3_recipe import recipe_actor, recipe_ppo

    model, norm_update = recipe_ppo(cfg, "keep", seed)
    state: dict[str, Any] = {"train_s": 0.0, "best": 0.0, "t95": None, "rollouts": 0,
                             "mark": time.perf_counter()}

    class Check(BaseCallback):
        def _on_rollout_start(self) -> None:
            # Runs after the previous update and its normaliser update: a finished update.
            state["train_s"] += time.perf_counter() - state["mark"]
            if state["rollouts"] > 0 and (state["rollouts"] - 1) % CHECK_EVERY == 0:
                succ = _success(_actor_act(recipe_actor(self.model)), episodes)
                state["best"] = max(state["best"], succ)
                if succ >= TARGET_SUCCESS:
                    state["t95"] = state["train_s"]
            state["rollouts"] += 1
            state["mark"] = time.perf_counter()

        def _on_step(self) -> bool:
            return state["t95"] is None and state["train_s"] < cap_s

    model.learn(10**12, callback=CallbackList([norm_update, Check()]))
    return {"t95": state["t95"], "best": state["best"], "steps": model.num_timesteps,
            "train_s": state["train_s"]}


def _sb3_defaults_to_quality(cap_s: float, episodes: int, seed: int) -> dict[str, Any]:
    state: dict[str, Any] = {"train_s": 0.0, "best": 0.0, "t95": None,
                             "mark": time.perf_counter(), "next": 0}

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
    model.learn(10**12, callback=_Timer(check))
    return {"t95": state["t95"], "best": state["best"], "steps": model.num_timesteps}


def time_to_quality(cap_s: float, episodes: int, seed: int) -> dict[str, Any]:
    """Wall time (eval excluded) to 95 % held-out success: our PPO-Exp against SB3 PPO with
    our recipe and with SB3's defaults."""
    cfg = PPOConfig()
    ours = _ours_to_quality(cfg, cap_s, episodes, seed)
    recipe = _sb3_recipe_to_quality(dataclasses.replace(cfg, algo="ppo-clip"), cap_s,
                                    episodes, seed)
    defaults = _sb3_defaults_to_quality(cap_s, episodes, seed)
    r_ratio, r_bound, r_is_bound = _ratio(recipe["t95"], ours["t95"], cap_s)
    d_ratio, d_bound, d_is_bound = _ratio(defaults["t95"], ours["t95"], cap_s)
    return {
        "cap_s": cap_s, "eval_episodes": episodes, "eval_seed": EVAL_SEED,
        "check_every_updates": CHECK_EVERY,
        "ours_time_to_95_s": ours["t95"], "ours_best_success": ours["best"],
        "ours_steps": ours["steps"], "ours_train_s": ours["train_s"],
        "sb3_recipe_time_to_95_s": recipe["t95"], "sb3_recipe_best_success": recipe["best"],
        "sb3_recipe_steps": recipe["steps"],
        "recipe_time_to_quality_ratio": r_ratio,
        "recipe_time_to_quality_ratio_lower_bound": r_bound,
        "recipe_time_to_quality_ratio_is_lower_bound": r_is_bound,
        # Throughput of the same two runs: what the ratio is made of when neither reaches 95 %.
        "ours_train_steps_per_s": ours["steps"] / max(ours["train_s"], 1e-9),
        "sb3_recipe_train_steps_per_s": recipe["steps"] / max(recipe["train_s"], 1e-9),
        "sb3_time_to_95_s": defaults["t95"], "sb3_best_success": defaults["best"],
        "sb3_steps": defaults["steps"],
        # The defaults' ratio keeps its old meaning: the bound itself when SB3 missed the cap.
        "time_to_quality_ratio": d_ratio if d_ratio is not None else d_bound,
        "time_to_quality_ratio_is_lower_bound": d_is_bound,
    }


def _profile_parts() -> dict[str, dict[str, tuple[Callable[..., Any], ...]]]:
    """Profile part -> the functions whose cumulative time it is, per phase."""
    from leader_brain.learning import ppo
    from leader_brain.learning.envs import FormationVectorEnv
    from leader_brain.learning.networks import Critic
    from leader_brain.learning.optim import GroupedClip

    return {
        "rollout": {"env step": (FormationVectorEnv.step,),
                    "policy forward": (GaussianActor.mean,), "value forward": (PPO._values,),
                    "GAE": (ppo.compute_gae,)},
        "update": {"actor forward": (GaussianActor.head,), "critic forward": (Critic.forward,),
                   "log_prob and entropy": (ppo.gaussian_log_prob, ppo.gaussian_entropy),
                   "backward": (torch.Tensor.backward,),
                   "optimizer step": (torch.optim.Adam.step,),
                   "grad-norm clip": (GroupedClip.__call__,),
                   "zero_grad": (torch.optim.Optimizer.zero_grad,),
                   "minibatch slicing": (PPO._minibatches,),
                   "normaliser update": (RunningNorm.update,)},
    }


def _code_key(fn: Callable[..., Any]) -> tuple[str, int, str]:
    code = inspect.unwrap(fn).__code__
    return code.co_filename, code.co_firstlineno, code.co_name


def _cumulative(stats: Any, fns: tuple[Callable[..., Any], ...]) -> float:
    keys = {_code_key(fn) for fn in fns}
    return float(sum(v[3] for k, v in stats.stats.items() if k in keys))


def profile_updates(updates: int, seed: int) -> dict[str, Any]:
    """Where our PPO-Exp's training time goes (the time-to-quality recipe), by part."""
    import cProfile
    import pstats

    from leader_brain.learning.envs import FormationVectorEnv

    cfg = PPOConfig()
    agent = PPO(cfg, FormationVectorEnv(num_envs=cfg.num_envs, task="keep"), seed)
    agent.collect()
    agent.update()  # warm-up: first-call allocations
    plain = {"rollout": 0.0, "update": 0.0}
    for _ in range(updates):
        t0 = time.perf_counter()
        agent.collect()
        t1 = time.perf_counter()
        agent.update()
        plain["rollout"] += t1 - t0
        plain["update"] += time.perf_counter() - t1
    out: dict[str, Any] = {"profile_updates": updates,
                           "profile_update_share": plain["update"] / sum(plain.values()),
                           "profile_rollout_s_per_update": plain["rollout"] / updates,
                           "profile_update_s_per_update": plain["update"] / updates}
    for phase, run in (("rollout", agent.collect), ("update", agent.update)):
        prof = cProfile.Profile()
        for _ in range(updates):
            if phase == "update":
                agent.collect()
            prof.enable()
            run()
            prof.disable()
            if phase == "rollout":
                agent.update()
        stats = pstats.Stats(prof)
        total = float(stats.total_tt)  # type: ignore[attr-defined]
        parts = {name: _cumulative(stats, fns) / total
                 for name, fns in _profile_parts()[phase].items()}
        parts["other"] = max(1.0 - sum(parts.values()), 0.0)
        out[f"profile_{phase}_parts"] = parts
    return out


def format_bench_train(r: dict[str, Any]) -> str:
    """The figures a reader compares, then every field."""
    def secs(t: float | None, cap: float) -> str:
        return f"{t:.1f} s" if t is not None else f"> {cap:.0f} s (not reached)"

    def ratio(value: float | None, bound: float | None) -> str:
        if value is not None:
            return f"{value:.2f}"
        return f"> {bound:.2f} (lower bound)" if bound is not None else "n/a (ours missed the cap)"

    cap = r["cap_s"]
    recipe = ratio(r["recipe_time_to_quality_ratio"], r["recipe_time_to_quality_ratio_lower_bound"])
    defaults = (ratio(None, r["time_to_quality_ratio"]) if r["time_to_quality_ratio_is_lower_bound"]
                else ratio(r["time_to_quality_ratio"], None))
    lines = [
        f"like for like (PPO-Clip, {r['like_for_like_steps']} steps): ours "
        f"{r['ours_steps_per_s']:,.0f} steps/s, SB3 {r['sb3_steps_per_s']:,.0f} steps/s, "
        f"ratio {r['like_for_like_ratio']:.2f}",
        f"training throughput, our recipe: ours {r['ours_train_steps_per_s']:,.0f} steps/s, "
        f"SB3 {r['sb3_recipe_train_steps_per_s']:,.0f} steps/s",
        f"time to 95 % held-out success (cap {cap:.0f} s each, eval excluded):",
        f"  ours (PPO-Exp defaults)     {secs(r['ours_time_to_95_s'], cap)}",
        f"  SB3 PPO with our recipe     {secs(r['sb3_recipe_time_to_95_s'], cap)}   ratio {recipe}",
        f"  SB3 PPO defaults            {secs(r['sb3_time_to_95_s'], cap)}   ratio {defaults}",
        *format_update_speed(r),
        *format_worker_scaling(r),
        f"profile of our PPO-Exp ({r['profile_updates']} updates): update "
        f"{100 * r['profile_update_share']:.0f} % of training time",
    ]
    for phase in ("rollout", "update"):
        parts = sorted(r[f"profile_{phase}_parts"].items(), key=lambda kv: -kv[1])
        lines.append(f"  {phase}: " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in parts))
    return "\n".join(lines)


def run_bench_train(args: argparse.Namespace) -> dict[str, Any]:
    """The comparisons and the profile; keys documented in the module docstring and
    docs/benchmarks.md."""
    steps, cap_s = _check(args)
    torch.set_num_threads(1)
    out: dict[str, Any] = {"full": bool(args.full)}
    out.update(like_for_like(steps, args.seed))
    out.update(time_to_quality(cap_s, args.eval_episodes, args.seed))
    out.update(worker_scaling(
        lambda: _ours_to_quality(PPOConfig(), cap_s, args.eval_episodes, args.seed),
        {"t95": out["ours_time_to_95_s"], "steps": out["ours_steps"],
         "train_s": out["ours_train_s"]}))
    out.update(update_speed(PPOConfig(), UPDATE_REPEATS, args.seed))
    out.update(profile_updates(PROFILE_UPDATES, args.seed))
    return out
