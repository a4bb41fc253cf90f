"""TD3 and DDPG from Stable-Baselines3 on our native vector env (paper Figure 7 baselines).

:class:`SB3VecEnv` presents :class:`leader_brain.learning.envs.FormationVectorEnv` as an SB3
``VecEnv``: SB3 expects a list of per-env info dicts with ``terminal_observation`` and
``TimeLimit.truncated`` where an episode ended, which this adapter builds from the native
env's SAME_STEP autoreset (``info["final_obs"]``). The algorithms themselves are SB3's.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import DDPG, TD3
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import VecEnv

from leader_brain.errors import UserError
from leader_brain.learning.config import SB3Config
from leader_brain.learning.envs.conventions import require_same_step
from leader_brain.learning.envs.mixture import TrainEnv
from leader_brain.learning.policy_file import save_policy_arrays
from leader_brain.learning.run_folder import (
    MetricsLog,
    StopFlag,
    TrainSpec,
    make_vector_env,
    policy_info,
    stop_on_signals,
)
from swarm_sitl.model.outcome import OUTCOME_NAMES, Outcome

SB3_CLASSES: dict[str, type[TD3] | type[DDPG]] = {"td3": TD3, "ddpg": DDPG}


class SB3VecEnv(VecEnv):
    """Our batched env behind SB3's VecEnv interface (no Python loop over sub-envs)."""

    def __init__(self, env: TrainEnv, reward_scale: float = 1.0) -> None:
        require_same_step(env, "SB3VecEnv")
        self.env = env
        self.reward_scale = reward_scale
        self.render_mode = None
        self._actions: np.ndarray | None = None
        self._seed: int | None = None
        self.ep_returns = np.zeros(env.num_envs)
        self.ep_lengths = np.zeros(env.num_envs, dtype=np.int64)
        self.finished: list[tuple[float, int]] = []
        """(unscaled return, outcome code) of episodes finished since last drained"""
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    def reset(self) -> np.ndarray:
        """Reset all episodes (seeded once by :meth:`seed`)."""
        obs, _ = self.env.reset(seed=self._seed)
        self._seed = None
        self.ep_returns[:] = 0.0
        self.ep_lengths[:] = 0
        return obs

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed the next reset (the native env has one generator for all sub-envs)."""
        self._seed = seed
        return [seed] * self.num_envs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions for :meth:`step_wait`."""
        self._actions = np.asarray(actions, dtype=np.float64)

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """Step every episode; ended ones carry SB3's terminal keys."""
        if self._actions is None:
            raise RuntimeError("SB3VecEnv.step_wait before step_async")
        obs, reward, term, trunc, info = self.env.step(self._actions)
        done = np.logical_or(term, trunc)
        self.ep_returns += reward
        self.ep_lengths += 1
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(done):
            infos[i] = {
                "terminal_observation": info["final_obs"][i],
                "TimeLimit.truncated": bool(trunc[i] and not term[i]),
                "episode": {"r": float(self.ep_returns[i]), "l": int(self.ep_lengths[i]),
                            "t": 0.0},
            }
            self.finished.append((float(self.ep_returns[i]), int(info["outcome"][i])))
            self.ep_returns[i] = 0.0
            self.ep_lengths[i] = 0
        return obs, reward * self.reward_scale, done, infos

    def close(self) -> None:
        """Nothing to release."""

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """Attributes are shared by all sub-envs of the native env."""
        if attr_name == "render_mode":
            return [None] * self.num_envs
        return [getattr(self.env, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        """Set an attribute on the shared env."""
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *args: Any, indices: Any = None,
                   **kwargs: Any) -> list[Any]:
        """Call a method of the shared env once per requested index."""
        return [getattr(self.env, method_name)(*args, **kwargs)
                for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        """The native env has no gymnasium wrappers."""
        return [False] * len(self._indices(indices))

    def _indices(self, indices: Any) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

    def drain(self) -> list[tuple[float, int]]:
        """Episodes finished since the last call."""
        out, self.finished = self.finished, []
        return out


def make_model(algo: str, cfg: SB3Config, venv: VecEnv, seed: int) -> TD3 | DDPG:
    """A fresh SB3 TD3/DDPG model on ``venv``."""
    shape = venv.action_space.shape
    if shape is None:
        raise ValueError(f"{algo}: the env's action space has no shape")
    act_dim = shape[0]
    noise = NormalActionNoise(np.zeros(act_dim), cfg.action_noise_std * np.ones(act_dim))
    return SB3_CLASSES[algo](
        "MlpPolicy", venv, learning_rate=cfg.learning_rate, buffer_size=cfg.buffer_size,
        batch_size=cfg.batch_size, learning_starts=cfg.learning_starts, gamma=cfg.gamma,
        tau=cfg.tau, train_freq=1, gradient_steps=cfg.gradient_steps, action_noise=noise,
        policy_kwargs={"net_arch": list(cfg.hidden), "activation_fn": torch.nn.Tanh},
        seed=seed, device="cpu", verbose=0,
    )


def sb3_actor_arrays(model: TD3 | DDPG) -> dict[str, np.ndarray]:
    """The deterministic actor of a TD3/DDPG model as policy-file arrays (identity norm)."""
    linears = [m for m in model.policy.actor.mu if isinstance(m, torch.nn.Linear)]
    obs_dim = linears[0].in_features
    out = {"norm.mean": np.zeros(obs_dim, np.float32), "norm.var": np.ones(obs_dim, np.float32)}
    for i, lin in enumerate(linears):
        out[f"body.{i}.w"] = lin.weight.detach().numpy().copy()
        out[f"body.{i}.b"] = lin.bias.detach().numpy().copy()
    return out


class _Logger(BaseCallback):
    """Writes a metrics row every ``log_every`` steps, checkpoints, and stops on signals."""

    def __init__(self, spec: TrainSpec, venv: SB3VecEnv, log: MetricsLog, stop: StopFlag,
                 save: Callable[[int], None],
                 updates: int, t_start: float, log_every: int) -> None:
        super().__init__()
        self.spec, self.venv, self.log, self.stop, self.save = spec, venv, log, stop, save
        self.log_every = log_every
        """env steps between rows (the run's SB3 config, defaults when ``spec.sb3`` is None)"""
        self.updates, self.t_start = updates, t_start
        self.next_log = 0
        self.last_row_steps = 0
        self.t_last = time.perf_counter()

    def _on_step(self) -> bool:
        steps = self.model.num_timesteps
        if steps >= self.next_log:
            if self.next_log > 0:
                self._row(steps, self.venv.drain())
            self.next_log = steps + self.log_every
        return self.stop.signum is None

    def flush(self) -> None:
        """Write the row of a partial last interval."""
        steps = self.model.num_timesteps
        if steps > self.last_row_steps:
            self._row(steps, self.venv.drain())

    def _row(self, steps: int, eps: list[tuple[float, int]]) -> None:
        self.updates += 1
        self.last_row_steps = steps
        now = time.perf_counter()
        n = len(eps)
        codes = np.asarray([c for _, c in eps], dtype=int)
        row: dict[str, float] = {
            "update": self.updates, "env_steps": steps, "wall_s": now - self.t_start,
            "steps_per_s": self.log_every / max(now - self.t_last, 1e-9),
            "episodes": n, "return_mean": float(np.mean([r for r, _ in eps])) if n else math.nan,
        }
        for i, name in enumerate(OUTCOME_NAMES):
            if i != Outcome.RUNNING:
                row[name] = float(np.mean(codes == i)) if n else math.nan
        self.t_last = now
        self.log.write(row)
        if self.updates % self.spec.checkpoint_every == 0:
            self.save(self.updates)


def train_sb3(spec: TrainSpec, resume: bool) -> int:
    """Train TD3/DDPG for ``spec.steps`` env steps into the run folder; exit code."""
    cfg = spec.sb3 or SB3Config()
    venv = SB3VecEnv(make_vector_env(spec, cfg.num_envs), cfg.reward_scale)
    ckpt = spec.out / "checkpoints"
    model_path, buffer_path = ckpt / "sb3_model.zip", ckpt / "sb3_replay.pkl"
    updates = 0
    if resume:
        if not model_path.exists():
            raise UserError(f"{model_path}: no checkpoint to resume from")
        try:
            model = SB3_CLASSES[spec.algo].load(model_path, env=venv, device="cpu")
            if buffer_path.exists():
                model.load_replay_buffer(buffer_path)
            updates = int((ckpt / "sb3_updates.txt").read_text())
        except Exception as exc:  # SB3 raises many types for damaged zips
            raise UserError(f"{model_path}: corrupt checkpoint ({type(exc).__name__})") from exc
    else:
        venv.seed(spec.seed)
        model = make_model(spec.algo, cfg, venv, spec.seed)

    def save(n_updates: int) -> None:
        ckpt.mkdir(parents=True, exist_ok=True)
        model.save(ckpt / "sb3_model.tmp.zip")
        os.replace(ckpt / "sb3_model.tmp.zip", model_path)
        model.save_replay_buffer(ckpt / "sb3_replay.tmp.pkl")
        os.replace(ckpt / "sb3_replay.tmp.pkl", buffer_path)
        (ckpt / "sb3_updates.txt").write_text(str(n_updates))

    log = MetricsLog(spec.out, updates if resume else None)
    code = 0
    try:
        with stop_on_signals() as stop:
            cb = _Logger(spec, venv, log, stop, save, updates, time.perf_counter(), cfg.log_every)
            remaining = spec.steps - model.num_timesteps
            if remaining > 0:
                model.learn(remaining, callback=cb, reset_num_timesteps=not resume,
                            progress_bar=spec.progress)
            cb.flush()
            save(cb.updates)
            if stop.signum is not None:
                print(f"\nstopped by signal {stop.signum} after {model.num_timesteps} steps; "
                      f"checkpoint saved; continue with --resume --out {spec.out}")
                return 128 + stop.signum
            m = spec.scenario.model
            save_policy_arrays(Path(spec.out) / "policy", sb3_actor_arrays(model), "mlp", "tanh",
                               (m.a_v_max_mps2, m.alpha_phi_max_radps2), policy_info(spec))
    finally:
        log.close()
    return code
