"""``swarm eval``: outcome statistics of a scripted controller or a trained policy."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

from leader_brain.bridge import mission_from_scenario
from leader_brain.commands import (
    add_backend_arg,
    add_scenario_args,
    check_backend,
    scenario_from_args,
)
from leader_brain.errors import UserError
from leader_brain.learning.core import FormationCore, scale_actions
from leader_brain.learning.evaluate import ActFn, EvalResult, evaluate, outcome_names
from leader_brain.runtime.controllers import CONTROLLERS, make_controller
from leader_brain.runtime.observation import build_observation
from swarm_sitl.config import Scenario

DEFAULT_EVAL_SEED = 20_000
"""evaluation seeds live far from the small training seeds"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``eval`` subcommand."""
    p = sub.add_parser("eval", help="evaluate a controller or policy over many episodes",
                       description=__doc__)
    who = p.add_mutually_exclusive_group()
    who.add_argument("--controller", choices=CONTROLLERS, help="scripted controller")
    who.add_argument("--policy", help="policy file, or 'default' for the shipped one")
    add_scenario_args(p)
    p.add_argument("--episodes", type=int, default=200, help="number of episodes (default 200)")
    p.add_argument("--seed", type=int, default=DEFAULT_EVAL_SEED,
                   help=f"evaluation seed (default {DEFAULT_EVAL_SEED})")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", type=Path, metavar="PNG", help="draw formation tracks to this file")
    add_backend_arg(p)
    p.set_defaults(func=run)


def policy_act_fn(spec: str) -> tuple[ActFn, str]:
    """An ActFn running a policy file through the numpy runtime."""
    from leader_brain.runtime.policy import load_policy

    try:
        policy = load_policy(spec)
    except (FileNotFoundError, ValueError, KeyError, OSError) as exc:
        raise UserError(f"cannot load policy {spec!r}: {exc}") from exc

    def act(view, core):
        return scale_actions(policy.act(build_observation(view, core.mission)), core)

    return act, f"policy {spec}"


def controller_act_fn(name: str, scenario: Scenario) -> tuple[ActFn, str]:
    """An ActFn running a scripted controller."""

    ctl = make_controller(name, mission_from_scenario(scenario))
    return (lambda view, core: ctl(view)), f"controller {name}"


def format_table(stats: dict, label: str) -> str:
    """A readable table of evaluation statistics."""
    rows = [
        ("episodes", f"{stats['episodes']}"),
        ("success", f"{100 * stats['success_rate']:.1f} %"),
        ("collision", f"{100 * stats['collision_rate']:.1f} %"),
        ("comm failure", f"{100 * stats['comm_failure_rate']:.1f} %"),
        ("obstacle hit", f"{100 * stats['obstacle_hit_rate']:.1f} %"),
        ("timeout", f"{100 * stats['timeout_rate']:.1f} %"),
        (f"return ({stats['reward_mode']} mode)",
         f"{stats['return_mean']:.2f} +- {stats['return_std']:.2f}"),
        ("formation error", f"{stats['formation_error_mean_m']:.2f} m"),
        (f"transmissions/step ({stats['comm_variant']})",
         f"{stats['transmissions_per_step']:.2f}"),
        ("episode time", f"{stats['episode_time_s_mean']:.1f} s"),
        ("decision time", f"{stats['decision_time_us_mean']:.1f} us"),
        ("backend", stats["backend"] + (f" ({stats['fdm_diverged']} FDMs diverged)"
                                        if "fdm_diverged" in stats else "")),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join([label] + [f"  {k:<{width}}  {v}" for k, v in rows])


def run(args: argparse.Namespace) -> int:
    """Evaluate and print the statistics."""
    if args.episodes < 1:
        raise UserError(f"--episodes must be >= 1, got {args.episodes}")
    check_backend(args.backend)
    scenario = scenario_from_args(args.task, args.overrides)
    if args.plot is not None:  # before the episodes, so a missing matplotlib fails at once
        from leader_brain.learning.plots import plot_tracks
    if args.policy:
        act, label = policy_act_fn(args.policy)
    else:
        act, label = controller_act_fn(args.controller or "slot", scenario)
    make_core: Callable[[Scenario, int], FormationCore] = FormationCore
    if args.backend == "jsbsim":
        from leader_brain.learning.jsbsim_core import JsbsimCore

        make_core = JsbsimCore
    res: EvalResult = evaluate(act, scenario, args.episodes, args.seed,
                               record_tracks=args.plot is not None, make_core=make_core)
    if args.plot is not None:
        plot_tracks(res.tracks, res.lengths, res.target, res.obstacle,
                    outcome_names(res.outcome), args.plot, f"{label}, task {args.task}")
    if args.json:
        print(json.dumps(res.stats))
    else:
        print(format_table(res.stats, f"{label} on task {args.task}, seed {args.seed}"))
        if args.plot is not None:
            print(f"  tracks plotted to {args.plot}")
    return 0
