"""``swarm train``: train a formation policy into a run folder (resumable).

Examples::

    swarm train --algo ppo-exp --task keep --steps 2000000 --seed 1 --out runs/exp1
    swarm train --resume --out runs/exp1            # continue after Ctrl-C or a crash
    swarm train --preset default-policy --seed 1 --out runs/default-policy --force
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
from pathlib import Path
from typing import Any, TypeVar

from leader_brain.commands import check_seed, scenario_from_args
from leader_brain.errors import UserError
from leader_brain.learning.config import (
    ALGOS,
    PPO_ALGOS,
    SB3_ALGOS,
    PPOConfig,
    SB3Config,
    field_docs,
)
from leader_brain.learning.presets import PRESETS
from swarm_sitl.model.config import TASKS

# the config dataclasses the flags fill in
_Config = TypeVar("_Config", PPOConfig, SB3Config)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _add_config_flags(group: argparse._ArgumentGroup, cls: type) -> None:
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        if f.name == "algo":
            continue
        default = f.default
        help_text = f"{docs.get(f.name, '')} (default: {default})"
        if isinstance(default, bool):
            group.add_argument(_flag(f.name), dest=f"cfg_{f.name}", default=None,
                               type=_parse_bool, metavar="{true,false}", help=help_text)
        elif isinstance(default, tuple):
            group.add_argument(_flag(f.name), dest=f"cfg_{f.name}", default=None, type=int,
                               nargs="+", metavar="N", help=help_text)
        else:
            group.add_argument(_flag(f.name), dest=f"cfg_{f.name}", default=None,
                               type=type(default), metavar=f.name.upper(), help=help_text)


def _parse_bool(text: str) -> bool:
    if text.lower() in ("true", "1", "yes"):
        return True
    if text.lower() in ("false", "0", "no"):
        return False
    raise argparse.ArgumentTypeError(f"expected true or false, got {text!r}")


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``train`` subcommand."""
    p = sub.add_parser("train", help="train a policy (PPO family or SB3 TD3/DDPG)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algo", help=f"one of {', '.join(ALGOS)} (default: ppo-exp)")
    p.add_argument("--task", help=f"one of {', '.join(TASKS)} (default: keep)")
    p.add_argument("--steps", type=int, help="total env steps (transitions) to train for")
    p.add_argument("--seed", type=int, default=None, help="training seed (default: 0)")
    p.add_argument("--out", type=Path, required=True, help="run folder")
    p.add_argument("--resume", action="store_true",
                   help="continue the run in --out from its latest checkpoint")
    p.add_argument("--force", action="store_true", help="replace an existing --out folder")
    p.add_argument("--preset", choices=sorted(PRESETS),
                   help="named recipe: algo, steps, scenario overrides and hyperparameters")
    p.add_argument("--checkpoint-every", type=int, default=None,
                   help="updates between checkpoints (default: 10)")
    p.add_argument("--val-every", type=int, default=25,
                   help="updates between validations; the best validated policy is kept as "
                   "policy/ (the last one as policy_last/); 0 keeps the last (default: 25)")
    p.add_argument("--val-episodes", type=int, default=200,
                   help="validation episodes, seeds apart from training and eval (default: 200)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
        help="override a scenario field, e.g. --set disturbance.sigma_uv_mps=1.5 (repeatable)")
    p.add_argument(
        "--variant", dest="variants", action="append", default=None,
        metavar="'SECTION.FIELD=VALUE; ...'",
        help="train an equal share of the envs on the scenario plus these overrides "
        "(';'-separated; repeatable, one share each; replaces the preset's variants; "
        "--variant '' alone trains every env on the scenario)")
    _add_config_flags(p.add_argument_group("PPO hyperparameters (ppo-exp, ppo-clip, ppo-kl)"),
                      PPOConfig)
    g = p.add_argument_group("TD3/DDPG options (Stable-Baselines3); prefixed --sb3-")
    docs = field_docs(SB3Config)
    for f in dataclasses.fields(SB3Config):
        kwargs = ({"type": int, "nargs": "+"} if isinstance(f.default, tuple)
                  else {"type": type(f.default)})
        g.add_argument("--sb3-" + f.name.replace("_", "-"), dest=f"sb3_{f.name}", default=None,
                       metavar=f.name.upper(),
                       help=f"{docs.get(f.name, '')} (default: {f.default})", **kwargs)
    p.set_defaults(func=run)


def _config_from_args(args: argparse.Namespace, cls: type[_Config], prefix: str,
                      base: dict[str, Any]) -> _Config:
    values = dict(base)
    for f in dataclasses.fields(cls):
        v = getattr(args, f"{prefix}{f.name}", None)
        if v is not None:
            values[f.name] = tuple(v) if isinstance(v, list) else v
    try:
        return cls(**values)
    except ValueError as exc:
        raise UserError(str(exc)) from exc


def _split_variant(text: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in text.split(";") if part.strip())


def run(args: argparse.Namespace) -> int:
    """Build the run spec from flags (or the run folder on --resume) and train."""
    from leader_brain.learning.run_folder import TrainSpec, load_spec, prepare_run_folder
    from leader_brain.learning.training import train

    check_seed(args.seed)
    command = "swarm " + shlex.join(sys.argv[1:]) if sys.argv[1:] else "swarm train"
    if args.resume:
        if args.force:
            raise UserError("--resume and --force contradict each other; pick one")
        if args.algo or args.task or args.preset or args.overrides or args.variants:
            raise UserError("--resume continues the run as recorded in its config.toml; "
                            "drop --algo/--task/--preset/--set/--variant (only --steps may change)")
        spec = load_spec(args.out, args.steps, progress=not args.no_progress)
        return train(spec, resume=True)
    preset = PRESETS.get(args.preset) if args.preset else None
    algo = args.algo or (preset.algo if preset else "ppo-exp")
    task = args.task or (preset.task if preset else "keep")
    if task not in TASKS:
        raise UserError(f"--task must be one of {', '.join(TASKS)}, got {task!r}")
    if algo not in ALGOS:
        raise UserError(f"--algo must be one of {', '.join(ALGOS)}, got {algo!r}")
    steps = args.steps if args.steps is not None else (preset.steps if preset else None)
    if steps is None:
        raise UserError("--steps is required (or a --preset that sets it)")
    overrides = tuple(preset.overrides if preset else ()) + tuple(args.overrides)
    scenario = scenario_from_args(task, overrides)
    ppo_base = {"algo": algo} if algo in PPO_ALGOS else {}
    ppo_base.update(dict(preset.ppo) if preset else {})
    ppo = (_config_from_args(args, PPOConfig, "cfg_", ppo_base) if algo in PPO_ALGOS
           else PPOConfig())
    sb3 = None
    if algo in SB3_ALGOS:
        sb3 = _config_from_args(args, SB3Config, "sb3_", {})
    variants = (tuple(preset.variants if preset else ()) if args.variants is None
                else tuple(_split_variant(text) for text in args.variants))
    if not any(variants):  # only empty variants: every env flies the scenario
        variants = ()
    spec = TrainSpec(
        algo=algo, task=task, steps=steps, seed=args.seed if args.seed is not None else 0,
        out=args.out, scenario=scenario, ppo=ppo, sb3=sb3,
        checkpoint_every=args.checkpoint_every or 10, val_every=args.val_every,
        val_episodes=args.val_episodes, overrides=overrides, variants=variants,
        command=command,
        progress=not args.no_progress,
    )
    prepare_run_folder(spec, force=args.force)
    return train(spec, resume=False)
