"""The training run folder: its spec, ``config.toml``, metrics and signal handling.

A run folder holds:

* ``config.toml`` -- the resolved scenario plus ``[train]`` (algo, seed, steps, command) and
  the algorithm's table (``[ppo]`` or ``[sb3]``); ``--resume`` reads it back;
* ``metrics.csv`` and ``tb/`` (TensorBoard events): one row per update;
* ``checkpoints/`` -- written atomically by the trainer (``leader_brain.learning.training``
  for the PPO family, ``leader_brain.learning.sb3_adapter`` for TD3/DDPG);
* ``policy/`` (best on validation) and ``policy_last/`` -- policy folders
  (``leader_brain.runtime.policy`` loads them).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import shutil
import signal
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, TypeVar

from torch.utils.tensorboard import SummaryWriter

from leader_brain.errors import UserError
from leader_brain.learning.config import ALGOS, PPO_ALGOS, SB3_ALGOS, PPOConfig, SB3Config
from leader_brain.learning.envs import FormationVectorEnv
from leader_brain.learning.envs.mixture import MixtureVectorEnv, TrainEnv, variant_scenario
from leader_brain.learning.policy_file import config_hash
from swarm_sitl.model.config import (
    ConfigError,
    Scenario,
    scenario_from_dict,
    scenario_to_toml,
    toml_value,
)

ConfigT = TypeVar("ConfigT", PPOConfig, SB3Config)
CONFIG_FILE = "config.toml"
METRICS_FILE = "metrics.csv"
METRIC_FIELDS = (
    "update", "env_steps", "wall_s", "steps_per_s", "episodes", "return_mean", "success",
    "collision", "comm_failure", "obstacle", "timeout", "formation_error_m", "policy_loss",
    "value_loss", "value_exp_loss", "entropy", "approx_kl", "clip_frac", "eps", "kl_beta",
    "adv_exp_mean", "val_success", "val_return", "disturbance",
)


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
    sb3: SB3Config | None = None
    """for td3/ddpg"""
    checkpoint_every: int = 10
    val_every: int = 25
    """updates between validations of the deterministic policy (0: keep the last policy)"""
    val_episodes: int = 200
    overrides: tuple[str, ...] = ()
    variants: tuple[tuple[str, ...], ...] = ()
    """scenario overrides per equal share of the training envs (``envs.mixture``), on top of
    ``scenario``; empty: every env flies ``scenario``"""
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
        variant_scenarios(self)


def config_from_table(cls: type[ConfigT], table: dict[str, Any], section: str) -> ConfigT:
    """Build a frozen config dataclass from a TOML table, with one-line errors."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(table) - names
    if unknown:
        raise UserError(f"[{section}]: unknown keys {sorted(unknown)}; allowed: {sorted(names)}")
    kwargs: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise UserError(f"[{section}] {exc}") from exc


def spec_to_toml(spec: TrainSpec) -> str:
    """``config.toml`` text: the scenario, then ``[train]`` and the algorithm table."""
    train = {"algo": spec.algo, "task": spec.task, "steps": spec.steps, "seed": spec.seed,
             "checkpoint_every": spec.checkpoint_every, "val_every": spec.val_every,
             "val_episodes": spec.val_episodes, "overrides": list(spec.overrides),
             "variants": [list(v) for v in spec.variants], "command": spec.command}
    parts = [scenario_to_toml(spec.scenario), "[train]"]
    parts += [f"{k} = {toml_value(v)}" for k, v in train.items()]
    algo_cfg: PPOConfig | SB3Config = spec.ppo
    section = "ppo"
    if spec.algo in SB3_ALGOS:
        algo_cfg, section = spec.sb3 or SB3Config(), "sb3"
    parts += ["", f"[{section}]"]
    parts += [f"{k} = {toml_value(v)}" for k, v in dataclasses.asdict(algo_cfg).items()]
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
    if algo in SB3_ALGOS:
        sb3_cfg = config_from_table(SB3Config, sb3_t or {}, "sb3")
    return TrainSpec(
        algo=algo, task=train["task"], steps=steps if steps is not None else train["steps"],
        seed=train["seed"], out=out, scenario=scenario, ppo=ppo_cfg, sb3=sb3_cfg,
        checkpoint_every=train["checkpoint_every"], val_every=train.get("val_every", 0),
        val_episodes=train.get("val_episodes", 200), overrides=tuple(train["overrides"]),
        variants=tuple(tuple(v) for v in train.get("variants", ())),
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


class StopFlag:
    """Set by SIGINT/SIGTERM so the loop can checkpoint and exit between updates."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self, signum: int, _frame: FrameType | None) -> None:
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
    residual: dict[str, Any] = dict(spec.ppo.residual_settings()) if (
        spec.algo in PPO_ALGOS and spec.ppo.residual) else {}
    return {"algo": spec.algo, "task": spec.task, "comm_variant": spec.scenario.comm.variant,
            **residual, "seed": spec.seed,
            "config_hash": config_hash(spec_to_toml(spec)), "command": spec.command}


def make_vector_env(spec: TrainSpec, num_envs: int) -> TrainEnv:
    """The native vector env for this run's scenario (a mixture with ``spec.variants``)."""
    residual = spec.ppo.residual if spec.algo in PPO_ALGOS else ""
    if spec.variants:
        return MixtureVectorEnv(num_envs, spec.scenario, spec.variants, residual=residual,
                                residual_scale=spec.ppo.residual_scale,
                                residual_leader=spec.ppo.residual_leader)
    return FormationVectorEnv(num_envs=num_envs, task=spec.task, scenario=spec.scenario,
                              residual=residual, residual_scale=spec.ppo.residual_scale,
                              residual_leader=spec.ppo.residual_leader)


def variant_scenarios(spec: TrainSpec) -> list[Scenario]:
    """The scenarios the run trains on: one per variant, or the run's own (UserError for a
    bad variant)."""
    if spec.variants and spec.algo not in PPO_ALGOS:
        raise UserError(f"variants train the PPO family only, not {spec.algo}")
    try:
        return [variant_scenario(spec.scenario, v) for v in spec.variants] or [spec.scenario]
    except ConfigError as exc:
        raise UserError(f"variant: {exc}") from exc
