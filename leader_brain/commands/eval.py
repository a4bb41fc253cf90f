"""``swarm eval``: outcome statistics of a scripted controller or a trained policy.

``--robustness [GRID]`` evaluates one or more ``--pilot``s over a grid of scenario
variations (``configs/robustness/<task>.toml`` by default; see
``leader_brain.learning.robustness``) and prints them side by side, each pilot judged
against ``slot`` by the paired, Holm-corrected test; ``--plot`` then draws the success heat
map. Its ``--json`` keeps every pilot's success in every episode (``success_per_episode``,
episode ``k`` the same for every pilot) and each point's test under ``against_slot``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from follower_firmware.dec_actor import is_dec_policy, load_dec_policy
from leader_brain.bridge import mission_from_scenario
from leader_brain.commands import (
    add_backend_arg,
    add_force_arg,
    add_scenario_args,
    check_backend,
    check_seed,
    policy_for_scenario,
    scenario_from_args,
)
from leader_brain.errors import UserError
from leader_brain.learning.core import FormationCore
from leader_brain.learning.evaluate import ActFn, EvalResult, evaluate, outcome_names
from leader_brain.learning.ma_eval import evaluate_dec
from leader_brain.runtime.controllers import CONTROLLERS, make_controller
from leader_brain.runtime.pilot import make_policy_pilot
from leader_brain.runtime.policy import PolicyFileError, resolve_policy_dir
from leader_brain.runtime.policy_check import load_checked_policy
from swarm_sitl.model.config import ConfigError, Scenario

DEFAULT_EVAL_SEED = 20_000
"""evaluation seeds live far from the small training seeds"""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``eval`` subcommand."""
    p = sub.add_parser("eval", help="evaluate a controller or policy over many episodes",
                       description=__doc__)
    who = p.add_mutually_exclusive_group()
    who.add_argument("--controller", choices=CONTROLLERS, help="scripted controller")
    who.add_argument("--policy", help="policy file, or 'default' for the shipped one")
    add_scenario_args(p)
    add_force_arg(p)
    p.add_argument("--episodes", type=int, default=None,
                   help="number of episodes (default 200, or the grid's per point)")
    p.add_argument("--seed", type=int, default=None,
                   help=f"evaluation seed (default {DEFAULT_EVAL_SEED}, or the grid's)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", type=Path, metavar="PNG",
                   help="draw formation tracks (with --robustness: the heat map) to this file")
    p.add_argument("--plot-states", type=Path, metavar="PNG",
                   help="draw heading, speed and x against time of the first episode "
                   "(the paper's Figures 9 and 10c/d)")
    p.add_argument("--robustness", nargs="?", const="", default=None, metavar="GRID",
                   help="evaluate over a robustness grid file (default: "
                   "configs/robustness/TASK.toml)")
    p.add_argument("--pilot", action="append", default=[], metavar="PILOT",
                   help="with --robustness: a controller name, 'default' or a policy folder "
                   "(repeatable; default: --policy or --controller)")
    add_backend_arg(p)
    p.set_defaults(func=run)


def policy_act_fn(spec: str, scenario: Scenario, force: bool = False) -> tuple[ActFn, str]:
    """An ActFn running a policy file through the numpy runtime (checked against the
    scenario's task and comm variant unless ``force``)."""
    path = policy_for_scenario(spec, scenario, force)
    mission = mission_from_scenario(scenario)
    try:
        pilot = make_policy_pilot(load_checked_policy(path, mission), mission)
    except PolicyFileError as exc:
        raise UserError(f"--policy {spec}: {exc}") from exc
    return (lambda view, core: pilot(view)), f"policy {spec}"


def controller_act_fn(name: str, scenario: Scenario) -> tuple[ActFn, str]:
    """An ActFn running a scripted controller."""

    ctl = make_controller(name, mission_from_scenario(scenario))
    return (lambda view, core: ctl(view)), f"controller {name}"


def format_table(stats: dict[str, Any], label: str) -> str:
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
        ("delta_x (last 10 steps)", f"{stats['delta_x_m']:.2f} m"),
        ("backend", stats["backend"] + (f" ({stats['fdm_diverged']} FDMs diverged)"
                                        if "fdm_diverged" in stats else "")),
    ]
    if stats["obstacle_clearance_min_m"] is not None:
        rows.append(("obstacle clearance (min)", f"{stats['obstacle_clearance_min_m']:.2f} m"))
    width = max(len(k) for k, _ in rows)
    return "\n".join([label] + [f"  {k:<{width}}  {v}" for k, v in rows])


def pilot_factory(spec: str, force: bool) -> Callable[[Scenario], ActFn]:
    """A robustness pilot: a controller name, or a policy (``default`` or a folder)."""
    if spec in CONTROLLERS:
        return lambda sc: controller_act_fn(spec, sc)[0]
    return lambda sc: policy_act_fn(spec, sc, force)[0]


def _core_of(backend: str) -> Callable[[Scenario, int], FormationCore]:
    """The core that flies ``backend``: the kinematic one, or JSBSim's FDMs in workers."""
    check_backend(backend)
    if backend == "jsbsim":
        from leader_brain.learning.jsbsim_core import JsbsimCore

        return JsbsimCore
    return FormationCore


def run_robustness(args: argparse.Namespace) -> int:
    """Evaluate the pilots over the grid and print the table (or JSON)."""
    from leader_brain.learning import robustness

    path = Path(args.robustness) if args.robustness else robustness.default_grid_path(args.task)
    try:
        grid = robustness.load_grid(path, args.overrides)
    except ConfigError as exc:
        raise UserError(str(exc)) from exc
    grid = dataclasses.replace(grid, episodes=args.episodes or grid.episodes,
                               seed=grid.seed if args.seed is None else args.seed)
    specs = args.pilot or [args.policy or args.controller or "slot"]
    if len(set(specs)) != len(specs):
        raise UserError(f"--pilot: each pilot once, got {specs}")
    pilots = {spec: pilot_factory(spec, args.force) for spec in specs}
    for make in pilots.values():  # refuse a pilot that cannot fly before any episode
        make(grid.scenario(grid.points[0], args.overrides))
    if args.plot is not None:
        from leader_brain.learning.plots import plot_robustness
    done = []

    def progress(label: str) -> None:
        done.append(label)
        print(f"[{len(done)}/{len(grid.points)}] {label}", file=sys.stderr, flush=True)

    rows = robustness.run_grid(grid, pilots, args.overrides, progress,
                               make_core=_core_of(args.backend))
    if args.plot is not None:
        plot_robustness(rows, specs, args.plot, f"success over {path.name}\n"
                        f"{grid.episodes} episodes per point, seed {grid.seed}")
    if args.json:
        print(json.dumps({"grid": str(path), "task": grid.task, "backend": args.backend,
                          "episodes": grid.episodes,
                          "seed": grid.seed, "pilots": specs, "points": rows,
                          "against_slot": robustness.verdicts(rows, specs)}))
    else:
        print(robustness.format_grid(rows, specs, grid.episodes))
        if args.plot is not None:
            print(f"heat map: {args.plot}")
    return 0


def _names_dec_policy(spec: str, task: str) -> bool:
    """Whether ``--policy spec`` is a decentralized policy (an unresolvable one is not: the
    centralized path says what is wrong with it)."""
    try:
        return is_dec_policy(resolve_policy_dir(spec, task))
    except PolicyFileError:
        return False


def _run_dec(args: argparse.Namespace, scenario: Scenario) -> int:
    """A decentralized policy: each UAV's actor on its own observation (kinematic only)."""
    if args.backend != "kinematic" or args.plot is not None or args.plot_states is not None:
        raise UserError(f"--policy {args.policy}: a decentralized policy evaluates on the "
                        "kinematic backend without plots")
    path = policy_for_scenario(args.policy, scenario, args.force)
    try:
        policy = load_dec_policy(path)
        stats = evaluate_dec(policy.act, scenario, args.episodes, args.seed,
                             **policy.residual_settings())
    except ValueError as exc:
        raise UserError(f"--policy {args.policy}: {exc}") from exc
    summary = {k: v for k, v in stats.items() if k not in ("outcome", "returns")}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"decentralized policy {args.policy} on task {args.task}, seed {args.seed}")
        print("\n".join(f"  {k:<24}  {v}" for k, v in summary.items()))
    return 0


def run(args: argparse.Namespace) -> int:
    """Evaluate and print the statistics."""
    check_seed(args.seed)
    if args.episodes is not None and args.episodes < 1:
        raise UserError(f"--episodes must be >= 1, got {args.episodes}")
    if args.robustness is not None:
        return run_robustness(args)
    if args.pilot:
        raise UserError("--pilot goes with --robustness; use --policy or --controller")
    args.episodes = args.episodes or 200
    args.seed = DEFAULT_EVAL_SEED if args.seed is None else args.seed
    check_backend(args.backend)
    scenario = scenario_from_args(args.task, args.overrides)
    if args.plot is not None or args.plot_states is not None:
        # before the episodes, so a missing matplotlib fails at once
        from leader_brain.learning.plots import plot_states, plot_tracks
    if args.policy and _names_dec_policy(args.policy, args.task):
        return _run_dec(args, scenario)
    if args.policy:
        act, label = policy_act_fn(args.policy, scenario, args.force)
    else:
        act, label = controller_act_fn(args.controller or "slot", scenario)
    make_core = _core_of(args.backend)
    res: EvalResult = evaluate(act, scenario, args.episodes, args.seed,
                               record_tracks=args.plot is not None
                               or args.plot_states is not None, make_core=make_core)
    if args.plot is not None:
        assert res.tracks is not None  # record_tracks was set for --plot
        plot_tracks(res.tracks[..., :2], res.lengths, res.target, res.obstacle,
                    outcome_names(res.outcome), args.plot, f"{label}, task {args.task}")
    if args.plot_states is not None:
        assert res.tracks is not None
        plot_states(res.tracks, int(res.lengths[0]), scenario.model.dt_s, args.plot_states,
                    f"{label}, task {args.task}, episode 0: {outcome_names(res.outcome)[0]}")
    if args.json:
        print(json.dumps(res.stats))
    else:
        print(format_table(res.stats, f"{label} on task {args.task}, seed {args.seed}"))
        for what, png in (("tracks", args.plot), ("states", args.plot_states)):
            if png is not None:
                print(f"  {what} plotted to {png}")
    return 0
