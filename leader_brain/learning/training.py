"""Training: the PPO family's loop over a run folder, with checkpoints, resume, validation
and progress; TD3/DDPG are handed to ``leader_brain.learning.sb3_adapter``.

The run folder itself (``config.toml``, metrics, signals) is ``leader_brain.learning.run_folder``.
The PPO checkpoint ``checkpoints/latest.pt`` is written atomically (temp file + rename) every
``checkpoint_every`` updates, on SIGINT/SIGTERM, and at the end.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from follower_firmware.residual import combine_residual, residual_scales
from leader_brain.bridge import mission_from_scenario
from leader_brain.errors import UserError
from leader_brain.learning.config import MA_ALGOS, PPO_ALGOS
from leader_brain.learning.core import FormationCore, scale_actions
from leader_brain.learning.dec_policy_file import save_dec_policy, torch_act
from leader_brain.learning.evaluate import evaluate
from leader_brain.learning.ma_eval import evaluate_dec
from leader_brain.learning.mappo import MultiAgentPPO
from leader_brain.learning.multiagent import MultiAgentBatch
from leader_brain.learning.networks import GaussianActor
from leader_brain.learning.policy_file import save_policy
from leader_brain.learning.ppo import PPO
from leader_brain.learning.run_folder import (
    MetricsLog,
    TrainSpec,
    make_vector_env,
    policy_info,
    stop_on_signals,
    variant_scenarios,
)
from leader_brain.learning.sb3_adapter import train_sb3
from leader_brain.learning.threads import torch_threads, training_threads
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.observation import build_observation
from leader_brain.runtime.view import LeaderView

CHECKPOINT = Path("checkpoints") / "latest.pt"
OnUpdate = Callable[[PPO | MultiAgentPPO, dict[str, Any]], None]
"""called after each PPO update with the agent and that update's metrics row"""
VAL_SEED = 90_000
"""validation seeds for picking the best policy: apart from training seeds (small) and from
``swarm eval``'s default test seeds (20000)"""


def atomic_torch_save(obj: Any, path: Path) -> None:
    """``torch.save`` to a temp file in the same folder, then rename over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """Read a checkpoint; a missing or corrupt one is a UserError."""
    if not path.exists():
        raise UserError(f"{path}: no checkpoint to resume from")
    try:
        ckpt: dict[str, Any] = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for damaged files
        raise UserError(f"{path}: corrupt checkpoint ({type(exc).__name__}); "
                        "delete it and retrain, or restore a copy") from exc
    return ckpt


def train(spec: TrainSpec, resume: bool, on_update: OnUpdate | None = None) -> int:
    """Run (or continue) training; returns the exit code (0 done, 130/143 on a signal).

    Torch runs on :func:`training_threads` threads (``OMP_NUM_THREADS``, else half the CPUs); a
    resumed PPO run keeps the count it was checkpointed with, so it repeats the run exactly.
    """
    with torch_threads(training_threads()):
        if spec.algo in PPO_ALGOS:
            return _train_ppo(spec, resume, on_update)
        return train_sb3(spec, resume)


def validate(actor: GaussianActor, spec: TrainSpec) -> tuple[float, float]:
    """(success rate, mean return) of the deterministic actor on the validation seeds."""

    cfg = spec.ppo
    baseline = make_controller(cfg.residual, mission_from_scenario(spec.scenario)) if (
        cfg.residual) else None

    def act(view: LeaderView, core: FormationCore) -> np.ndarray:
        obs = torch.from_numpy(build_observation(view, core.mission))
        action = scale_actions(actor.act_deterministic(obs).numpy(), core)
        if baseline is None:
            return action
        return combine_residual(baseline(view), action,
                                residual_scales(cfg.residual_scale, cfg.residual_leader),
                                core.params.action_max)

    # With variants, the score is the mean over them, each on its share of the episodes.
    scenarios = variant_scenarios(spec)
    per = max(spec.val_episodes // len(scenarios), 1)
    scores = [evaluate(act, sc, per, VAL_SEED).stats for sc in scenarios]
    return (float(np.mean([s["success_rate"] for s in scores])),
            float(np.mean([s["return_mean"] for s in scores])))


def _make_agent(spec: TrainSpec) -> PPO | MultiAgentPPO:
    """The PPO-family learner of ``spec.algo``: the leader's, or six UAVs' (``mappo``)."""
    if spec.algo not in MA_ALGOS:
        return PPO(spec.ppo, make_vector_env(spec, spec.ppo.num_envs), spec.seed)
    if spec.variants:
        raise UserError(f"--variant is not supported by {spec.algo}; train one scenario")
    try:
        batch = MultiAgentBatch(spec.scenario, spec.ppo.num_envs,
                                **spec.ppo.residual_settings())
    except ValueError as exc:
        raise UserError(f"{spec.algo}: {exc}") from exc
    return MultiAgentPPO(spec.ppo, batch, spec.seed)


def _validate(agent: PPO | MultiAgentPPO, spec: TrainSpec) -> tuple[float, float]:
    if isinstance(agent, MultiAgentPPO):
        stats = evaluate_dec(torch_act(agent.actor), spec.scenario, spec.val_episodes,
                             VAL_SEED, **spec.ppo.residual_settings())
        return stats["success_rate"], stats["return_mean"]
    return validate(agent.actor, spec)


def _save(agent: PPO | MultiAgentPPO, path: Path, spec: TrainSpec,
          info: dict[str, Any]) -> None:
    if isinstance(agent, MultiAgentPPO):
        save_dec_policy(path, agent.actor, _action_scale(spec), info)
    else:
        save_policy(path, agent.actor, _action_scale(spec), info)


def _train_ppo(spec: TrainSpec, resume: bool, on_update: OnUpdate | None) -> int:
    ckpt_path = spec.out / CHECKPOINT
    agent = _make_agent(spec)
    wall_offset = 0.0
    best: tuple[float, float] | None = None
    if resume:
        state = load_checkpoint(ckpt_path)
        try:
            agent.load_state_dict(state["agent"])
        except (KeyError, RuntimeError, ValueError) as exc:
            raise UserError(f"{ckpt_path}: checkpoint does not match this run's config "
                            f"({type(exc).__name__}: {exc})") from exc
        wall_offset = state["wall_s"]
        best = state.get("best")
        # The run's own thread count: another would round the update's sums otherwise (a
        # checkpoint without it is from when training always ran on one thread).
        torch.set_num_threads(state.get("torch_threads", 1))
    log = MetricsLog(spec.out, agent.updates if resume else None)
    bar = _progress(spec, agent.env_steps)
    t_start = time.perf_counter() - wall_offset

    def checkpoint() -> None:
        atomic_torch_save({"agent": agent.state_dict(), "best": best,
                           "wall_s": time.perf_counter() - t_start,
                           "torch_threads": torch.get_num_threads()}, ckpt_path)

    def keep_if_best(row: dict[str, Any]) -> None:
        # The deployed policy is the best on validation seeds, not merely the last.
        nonlocal best
        score = _validate(agent, spec)
        row["val_success"], row["val_return"] = score
        if best is None or score > best:
            best = score
            _save(agent, spec.out / "policy", spec,
                  {**policy_info(spec), "env_steps": agent.env_steps,
                   "val_success": score[0], "val_return": score[1]})

    code = 0
    try:
        with stop_on_signals() as stop:
            while agent.env_steps < spec.steps:
                t0 = time.perf_counter()
                rs = agent.collect()
                if spec.ppo.lr_anneal:
                    agent.set_lr_fraction(max(1.0 - agent.env_steps / spec.steps, 0.0))
                us = agent.update()
                sps = spec.ppo.rollout_size / max(time.perf_counter() - t0, 1e-9)
                row = {"update": agent.updates, "env_steps": agent.env_steps,
                       "wall_s": time.perf_counter() - t_start, "steps_per_s": sps,
                       "episodes": rs.episodes, "return_mean": rs.return_mean,
                       **rs.outcome_rates, "formation_error_m": rs.formation_error_m,
                       **us._asdict(), "adv_exp_mean": rs.adv_exp_mean,
                       "disturbance": rs.disturbance}
                last = agent.env_steps >= spec.steps
                if spec.val_every and (agent.updates % spec.val_every == 0 or last):
                    keep_if_best(row)
                log.write(row)
                if bar is not None:
                    bar.update(spec.ppo.rollout_size)
                    bar.set_postfix_str(
                        f"{sps:,.0f} st/s ret {rs.return_mean:.2f} "
                        f"succ {rs.outcome_rates['success']:.2f} eps {us.eps:.3f}")
                if on_update is not None:
                    on_update(agent, row)
                if agent.updates % spec.checkpoint_every == 0:
                    checkpoint()
                if stop.signum is not None:
                    checkpoint()
                    code = 128 + stop.signum
                    print(f"\nstopped by signal {stop.signum} after {agent.env_steps} steps; "
                          f"checkpoint saved; continue with --resume --out {spec.out}")
                    return code
            if spec.val_every and best is None:  # e.g. resumed past the end before a check
                keep_if_best({})
            checkpoint()
            info = {**policy_info(spec), "env_steps": agent.env_steps}
            _save(agent, spec.out / ("policy_last" if spec.val_every else "policy"), spec, info)
    finally:
        log.close()
        if bar is not None:
            bar.close()
    return code


def _action_scale(spec: TrainSpec) -> tuple[float, float]:
    m = spec.scenario.model
    return (m.a_v_max_mps2, m.alpha_phi_max_radps2)


def _progress(spec: TrainSpec, initial: int) -> tqdm | None:
    if not spec.progress:
        return None
    return tqdm(total=spec.steps, initial=initial, unit="st", dynamic_ncols=True,
                desc=f"{spec.algo} {spec.task}")
