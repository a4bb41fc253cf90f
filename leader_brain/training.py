"""Training runs: the run folder, metrics, checkpoints, resume, signals, progress.

A run folder holds:

* ``config.toml`` -- the resolved scenario plus ``[train]`` (algo, seed, steps, command) and
  the algorithm's table (``[ppo]`` or ``[sb3]``); ``--resume`` reads it back.
* ``metrics.csv`` and ``tb/`` (TensorBoard events): one row per update.
* ``checkpoints/latest.pt`` -- written atomically (temp file + rename) every
  ``checkpoint_every`` updates, on SIGINT/SIGTERM, and at the end.
* ``policy/`` -- the final policy folder (``leader_brain.policy_runtime`` loads it).
"""

from __future__ import annotations

import ast
import csv
import dataclasses
import inspect
import math
import os
import shutil
import signal
import time
import tomllib
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from leader_brain.commands import UserError
from leader_brain.policy_file import config_hash, save_policy
from leader_brain.ppo import PPO, PPO_ALGOS, PPOConfig
from swarm_sitl.config import ConfigError, Scenario, scenario_from_dict, scenario_to_toml

ALGOS = (*PPO_ALGOS, "td3", "ddpg")
CONFIG_FILE = "config.toml"
METRICS_FILE = "metrics.csv"
CHECKPOINT = Path("checkpoints") / "latest.pt"
METRIC_FIELDS = (
    "update", "env_steps", "wall_s", "steps_per_s", "episodes", "return_mean", "success",
    "collision", "comm_failure", "obstacle", "timeout", "formation_error_m", "policy_loss",
    "value_loss", "value_exp_loss", "entropy", "approx_kl", "clip_frac", "eps", "kl_beta",
    "adv_exp_mean", "val_success", "val_return",
)
VAL_SEED = 90_000
"""validation seeds for picking the best policy: apart from training seeds (small) and from
``swarm eval``'s default test seeds (20000)"""


@dataclass(frozen=True)
class TrainSpec:
    """One training run, fully resolved (what ``config.toml`` records)."""

    algo: str
    task: str
    steps: int
    seed: int
    out: Path
    scenario: Scenario
    ppo: PPOConfig = field(default_factory=PPOConfig)
    sb3: Any = None
    """``leader_brain.sb3_adapter.SB3Config`` for td3/ddpg"""
    checkpoint_every: int = 10
    val_every: int = 25
    """updates between validations of the deterministic policy (0: keep the last policy)"""
    val_episodes: int = 200
    overrides: tuple[str, ...] = ()
    command: str = ""
    progress: bool = True

    def __post_init__(self) -> None:
        if self.algo not in ALGOS:
            raise UserError(f"--algo must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        if self.steps < 1:
            raise UserError(f"--steps must be a positive number of env steps, got {self.steps}")
        if self.checkpoint_every < 1:
            raise UserError(f"--checkpoint-every must be >= 1, got {self.checkpoint_every}")
        if self.val_every < 0 or self.val_episodes < 1:
            raise UserError("--val-every must be >= 0 and --val-episodes >= 1")


def field_docs(cls: type) -> dict[str, str]:
    """Attribute docstrings of a dataclass (the string literal after each field)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for prev, node in zip(body, body[1:], strict=False):
        if (isinstance(prev, ast.AnnAssign) and isinstance(prev.target, ast.Name)
                and isinstance(node, ast.Expr) and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str)):
            docs[prev.target.id] = node.value.value.strip()
    return docs


def config_from_table(cls: type, table: dict[str, Any], section: str) -> Any:
    """Build a frozen config dataclass from a TOML table, with one-line errors."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(table) - names
    if unknown:
        raise UserError(f"[{section}]: unknown keys {sorted(unknown)}; allowed: {sorted(names)}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise UserError(f"[{section}] {exc}") from exc


def _toml_scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, tuple | list):
        return "[" + ", ".join(_toml_scalar(x) for x in v) + "]"
    return repr(v)


def spec_to_toml(spec: TrainSpec) -> str:
    """``config.toml`` text: the scenario, then ``[train]`` and the algorithm table."""
    train = {"algo": spec.algo, "task": spec.task, "steps": spec.steps, "seed": spec.seed,
             "checkpoint_every": spec.checkpoint_every, "val_every": spec.val_every,
             "val_episodes": spec.val_episodes, "overrides": list(spec.overrides),
             "command": spec.command}
    parts = [scenario_to_toml(spec.scenario), "[train]"]
    parts += [f"{k} = {_toml_scalar(v)}" for k, v in train.items()]
    algo_cfg, section = (spec.ppo, "ppo") if spec.algo in PPO_ALGOS else (spec.sb3, "sb3")
    parts += ["", f"[{section}]"]
    parts += [f"{k} = {_toml_scalar(v)}" for k, v in dataclasses.asdict(algo_cfg).items()]
    return "\n".join(parts) + "\n"


def load_spec(out: Path, steps: int | None, progress: bool) -> TrainSpec:
    """Read a run folder's ``config.toml`` back into a TrainSpec (for ``--resume``)."""
    path = out / CONFIG_FILE
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise UserError(f"{out}: no {CONFIG_FILE}; is this a run folder?") from exc
    except tomllib.TOMLDecodeError as exc:
        raise UserError(f"{path}: not valid TOML ({exc})") from exc
    train = data.pop("train", None)
    ppo_t, sb3_t = data.pop("ppo", None), data.pop("sb3", None)
    if train is None:
        raise UserError(f"{path}: missing [train] table")
    try:
        scenario = scenario_from_dict(data)
    except ConfigError as exc:
        raise UserError(f"{path}: {exc}") from exc
    algo = train.get("algo")
    ppo_cfg = config_from_table(PPOConfig, ppo_t or {}, "ppo") if algo in PPO_ALGOS else PPOConfig()
    sb3_cfg = None
    if algo in ("td3", "ddpg"):
        from leader_brain.sb3_adapter import SB3Config

        sb3_cfg = config_from_table(SB3Config, sb3_t or {}, "sb3")
    return TrainSpec(
        algo=algo, task=train["task"], steps=steps if steps is not None else train["steps"],
        seed=train["seed"], out=out, scenario=scenario, ppo=ppo_cfg, sb3=sb3_cfg,
        checkpoint_every=train["checkpoint_every"], val_every=train.get("val_every", 0),
        val_episodes=train.get("val_episodes", 200), overrides=tuple(train["overrides"]),
        command=train["command"], progress=progress,
    )


def prepare_run_folder(spec: TrainSpec, force: bool) -> None:
    """Create a fresh run folder; an existing one needs ``--resume`` or ``--force``."""
    if spec.out.exists() and any(spec.out.iterdir()):
        if not force:
            raise UserError(f"{spec.out} already exists; pass --resume to continue it, "
                            "--force to replace it, or choose another --out")
        shutil.rmtree(spec.out)
    spec.out.mkdir(parents=True, exist_ok=True)
    (spec.out / CONFIG_FILE).write_text(spec_to_toml(spec))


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
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:  # torch raises many types for damaged files
        raise UserError(f"{path}: corrupt checkpoint ({type(exc).__name__}); "
                        "delete it and retrain, or restore a copy") from exc


class StopFlag:
    """Set by SIGINT/SIGTERM so the loop can checkpoint and exit between updates."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self, signum: int, _frame: Any) -> None:
        self.signum = signum


@contextmanager
def stop_on_signals() -> Iterator[StopFlag]:
    """Route SIGINT and SIGTERM to a StopFlag for the duration of the block."""
    flag = StopFlag()
    old = {s: signal.signal(s, flag) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


class MetricsLog:
    """``metrics.csv`` plus TensorBoard; on resume rows past the checkpoint are dropped."""

    def __init__(self, out: Path, resume_update: int | None) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.path = out / METRICS_FILE
        rows: list[dict[str, str]] = []
        if resume_update is not None and self.path.exists():
            with open(self.path, newline="") as fh:
                rows = [r for r in csv.DictReader(fh) if int(r["update"]) <= resume_update]
        self.fh = open(self.path, "w", newline="")  # noqa: SIM115 (closed in close())
        self.writer = csv.DictWriter(self.fh, fieldnames=METRIC_FIELDS)
        self.writer.writeheader()
        self.writer.writerows(rows)
        self.tb = SummaryWriter(str(out / "tb"), purge_step=resume_update)

    def write(self, row: dict[str, float]) -> None:
        """Append one update's metrics."""
        self.writer.writerow({k: row.get(k, "") for k in METRIC_FIELDS})
        self.fh.flush()
        for k, v in row.items():
            if k != "update" and isinstance(v, int | float) and math.isfinite(v):
                self.tb.add_scalar(f"train/{k}", v, int(row["update"]))

    def close(self) -> None:
        """Flush and close both sinks."""
        self.fh.close()
        self.tb.close()


def policy_info(spec: TrainSpec) -> dict[str, Any]:
    """Metadata recorded in the policy file."""
    return {"algo": spec.algo, "task": spec.task, "seed": spec.seed,
            "config_hash": config_hash(spec_to_toml(spec)), "command": spec.command}


def make_vector_env(spec: TrainSpec, num_envs: int) -> Any:
    """The native vector env for this run's scenario."""
    from leader_brain.envs import FormationVectorEnv

    return FormationVectorEnv(num_envs=num_envs, task=spec.task, scenario=spec.scenario)


def train(spec: TrainSpec, resume: bool, on_update: Any = None) -> int:
    """Run (or continue) training; returns the exit code (0 done, 130/143 on a signal)."""
    torch.set_num_threads(1)
    if spec.algo in PPO_ALGOS:
        return _train_ppo(spec, resume, on_update)
    from leader_brain.sb3_adapter import train_sb3

    return train_sb3(spec, resume)


def validate(actor: Any, spec: TrainSpec) -> tuple[float, float]:
    """(success rate, mean return) of the deterministic actor on the validation seeds."""
    from leader_brain.envs.vector import scale_actions
    from leader_brain.evaluate import evaluate
    from leader_brain.observation import build_observation

    def act(view: Any, core: Any) -> Any:
        obs = torch.from_numpy(build_observation(view, core.mission))
        return scale_actions(actor.act_deterministic(obs).numpy(), core)

    stats = evaluate(act, spec.scenario, spec.val_episodes, VAL_SEED).stats
    return stats["success_rate"], stats["return_mean"]


def _train_ppo(spec: TrainSpec, resume: bool, on_update: Any) -> int:
    ckpt_path = spec.out / CHECKPOINT
    agent = PPO(spec.ppo, make_vector_env(spec, spec.ppo.num_envs), spec.seed)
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
    log = MetricsLog(spec.out, agent.updates if resume else None)
    bar = _progress(spec, agent.env_steps)
    t_start = time.perf_counter() - wall_offset

    def checkpoint() -> None:
        atomic_torch_save({"agent": agent.state_dict(), "best": best,
                           "wall_s": time.perf_counter() - t_start}, ckpt_path)

    def keep_if_best(row: dict[str, Any]) -> None:
        # The deployed policy is the best on validation seeds, not merely the last.
        nonlocal best
        score = validate(agent.actor, spec)
        row["val_success"], row["val_return"] = score
        if best is None or score > best:
            best = score
            save_policy(spec.out / "policy", agent.actor, _action_scale(spec),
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
                       **us._asdict(), "adv_exp_mean": rs.adv_exp_mean}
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
            save_policy(spec.out / ("policy_last" if spec.val_every else "policy"), agent.actor,
                        _action_scale(spec), info)
    finally:
        log.close()
        if bar is not None:
            bar.close()
    return code


def _action_scale(spec: TrainSpec) -> tuple[float, float]:
    m = spec.scenario.model
    return (m.a_v_max_mps2, m.alpha_phi_max_radps2)


def _progress(spec: TrainSpec, initial: int) -> Any:
    if not spec.progress:
        return None
    from tqdm import tqdm

    return tqdm(total=spec.steps, initial=initial, unit="st", dynamic_ncols=True,
                desc=f"{spec.algo} {spec.task}")


def ppo_overrides(pairs: Sequence[str], base: PPOConfig) -> PPOConfig:
    """Apply ``field=value`` strings (TOML literals) to a PPOConfig."""
    return _apply_pairs(pairs, base, "ppo")


def _apply_pairs(pairs: Sequence[str], base: Any, section: str) -> Any:
    table = dataclasses.asdict(base)
    for text in pairs:
        if "=" not in text:
            raise UserError(f"{section} override {text!r}: expected field=value")
        key, raw = (s.strip() for s in text.split("=", 1))
        if key not in table:
            raise UserError(f"{section} override {key!r}: unknown; allowed: {sorted(table)}")
        try:
            table[key] = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            table[key] = raw
    return config_from_table(type(base), table, section)
