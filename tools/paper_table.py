"""The paper's Table 3 on this stack: every row on the same held-out episodes, with T.

Reads the run folders ``RUNS/<row>-s<seed>`` that ``tools/paper_table_train.sh`` trains,
evaluates each policy on ``--episodes`` episodes from ``--seed`` (never a training or
validation seed) in both reward modes, adds the scripted ``greedy`` and ``slot`` references,
measures T (``--timing-episodes`` one-env episodes per row), pairs rows on the same episodes
with the exact McNemar test, and prints a markdown table (``--json`` writes everything).

A row is evaluated on the scenario it trained on (``config.toml``); ``--set`` adds overrides
to every row's scenario (e.g. an in-range formation). Decentralized rows (``policy.json``
``"kind": "dec"``) run their six actors on each UAV's own observation; a residual policy
(``policy.json`` ``residual``) flies on its controller, whose compute counts in T.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from follower_firmware.dec_actor import DecPolicy, is_dec_policy, load_dec_policy
from follower_firmware.local_observation import local_observations
from leader_brain.bridge import mission_from_scenario
from leader_brain.learning.core import FormationCore
from leader_brain.learning.evaluate import evaluate
from leader_brain.learning.ma_eval import evaluate_dec
from leader_brain.learning.mcnemar import mcnemar_exact
from leader_brain.learning.multiagent import MultiAgentBatch
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.observation import build_observation
from leader_brain.runtime.pilot import make_policy_pilot
from leader_brain.runtime.policy import NumpyPolicy, load_npz_policy
from swarm_sitl.model.config import Scenario, scenario_from_dict, scenario_to_dict
from swarm_sitl.model.config import apply_overrides as apply_to_dict
from swarm_sitl.model.outcome import Outcome

MODES = ("default", "paper")
ROWS = ("ppo-exp", "ppo-exp-dec", "ppo-exp-pro", "ppo-exp-pro-inrange", "ppo-clip", "ippo")


def _scenario(run: Path, extra: list[str]) -> Scenario:
    data = tomllib.loads((run / "config.toml").read_text())
    for key in ("train", "ppo", "sb3"):
        data.pop(key, None)
    return scenario_from_dict(apply_to_dict(data, extra))


def _with(sc: Scenario, overrides: list[str]) -> Scenario:
    return scenario_from_dict(apply_to_dict(scenario_to_dict(sc), overrides))


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson 95 % interval of ``k`` successes in ``n``."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    d = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / d
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, mid - half), min(1.0, mid + half))


def _mean_ci(x: list[float]) -> tuple[float, float]:
    """Mean and the 95 % t half-width over training seeds."""
    t975 = {1: 12.71, 2: 4.30, 3: 3.18, 4: 2.78, 5: 2.57}
    a = np.asarray(x, dtype=float)
    if a.size < 2:
        return float(a.mean()), math.nan
    return float(a.mean()), float(t975.get(a.size - 1, 2.0) * a.std(ddof=1) / math.sqrt(a.size))


def eval_pilot(pilot: NumpyPolicy | DecPolicy | str, sc: Scenario, episodes: int,
               seed: int) -> dict[str, Any]:
    """One pilot's statistics and per-episode outcomes on ``episodes`` from ``seed``."""
    if isinstance(pilot, DecPolicy):
        return evaluate_dec(pilot.act, sc, episodes, seed, **pilot.residual_settings())
    missed: list[np.ndarray] = []
    if isinstance(pilot, str):
        ctrl = make_controller(pilot, mission_from_scenario(sc))

        def act(view: Any, core: FormationCore) -> np.ndarray:
            missed.append((~core.downlink[:, 1:]).sum(axis=1))
            return ctrl(view)
    else:
        fly = make_policy_pilot(pilot, mission_from_scenario(sc))

        def act(view: Any, core: FormationCore) -> np.ndarray:
            missed.append((~core.downlink[:, 1:]).sum(axis=1))
            return fly(view)
    res = evaluate(act, sc, episodes, seed)
    # the leader's downlink at each decision of each episode's own steps
    live = np.arange(len(missed))[:, None] < res.lengths[None, :]
    unreached = float(np.sum(np.asarray(missed) * live) / max(5 * res.lengths.sum(), 1))
    return {**res.stats, "unreached_share": unreached, "outcome": res.outcome.tolist(),
            "returns": res.returns.tolist()}


def timing(pilot: NumpyPolicy | DecPolicy, sc: Scenario, episodes: int,
           seed: int) -> dict[str, float]:
    """T per 200-step episode on one env, in ms of this thread's CPU time (a loaded machine
    preempts wall time): every decision's compute summed (``all_decisions``), the deployed
    per-step latency summed (the slowest of six hosts for a dec policy), and the forward
    passes alone (``inference``). A residual's decision includes its baseline: each UAV's
    own slot command for a dec policy, the controller for a centralized one."""
    tot = lat = inf = 0.0
    steps = 0
    for e in range(episodes):
        if isinstance(pilot, DecPolicy):
            batch = MultiAgentBatch(sc, 1, autoreset=False, **pilot.residual_settings())
            batch.reset(seed=seed + e)
            c = batch.core
            for _ in range(sc.max_steps):
                acts = np.zeros((1, 6, 2))
                per = []
                for i in range(6):
                    t0 = time.thread_time()
                    o = local_observations(batch.known, batch.known_age_s, c.target,
                                           c.obstacle, c.ref_heading, c.mission,
                                           agents=np.array([i]))[:, 0]
                    t1 = time.thread_time()
                    a = pilot.act_agent(i, o)
                    t2 = time.thread_time()
                    base = batch.agent_baseline(i) if pilot.residual else None
                    acts[:, i] = pilot.on_baseline(i, a, base)
                    t3 = time.thread_time()
                    per.append(t3 - t0)
                    inf += t2 - t1
                tot += sum(per)
                lat += max(per)
                steps += 1
                res = batch.step_physical(acts)
                if res.terminated[0] or res.truncated[0]:
                    break
        else:
            core = FormationCore(sc, 1)
            core.reset(seed=seed + e)
            fly = make_policy_pilot(pilot, core.mission)
            for _ in range(sc.max_steps):
                t0 = time.thread_time()
                view = core.view()
                obs = build_observation(view, core.mission)
                t1 = time.thread_time()
                a = pilot.act_physical(obs)
                t2 = time.thread_time()
                a = fly.on_baseline(view, a)  # a residual's decision includes its controller
                t3 = time.thread_time()
                tot += t3 - t0
                lat += t3 - t0
                inf += t2 - t1
                steps += 1
                r = core.step(a)
                if r.terminated[0] or r.truncated[0]:
                    break
    per_ep = 200.0 / max(steps, 1) * 1e3
    return {"all_decisions_ms": tot * per_ep, "latency_ms": lat * per_ep,
            "inference_ms": inf * per_ep, "steps_timed": float(steps)}


def load(run: Path) -> NumpyPolicy | DecPolicy:
    """The run's best-on-validation policy, whatever its kind."""
    return load_dec_policy(run) if is_dec_policy(run) else load_npz_policy(run)


def paired(a: list[int], b: list[int], code: int) -> tuple[int, int, float]:
    """Discordant counts of ``outcome == code`` (a only, b only) and the exact p-value."""
    x, y = np.asarray(a) == code, np.asarray(b) == code
    bb, cc = int(np.sum(x & ~y)), int(np.sum(~x & y))
    return bb, cc, mcnemar_exact(bb, cc)


def main(argv: list[str] | None = None) -> int:
    """Evaluate every row found under ``--runs``; print the table."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--runs", type=Path, default=Path("runs/table"))
    p.add_argument("--episodes", type=int, default=500)
    p.add_argument("--seed", type=int, default=20000)
    p.add_argument("--timing-episodes", type=int, default=3)
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   help="scenario override added to every row (SECTION.FIELD=VALUE)")
    p.add_argument("--rows", default=",".join(ROWS), help="comma-separated rows")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    out: dict[str, Any] = {"rows": {}, "args": {k: str(v) for k, v in vars(args).items()}}
    base_sc: Scenario | None = None
    for row in args.rows.split(","):
        runs = sorted(args.runs.glob(f"{row}-s*"))
        # only finished runs: policy_last/ is written at the end of training
        runs = [r for r in runs if (r / "policy_last" / "policy.json").exists()]
        if not runs:
            print(f"{row}: no finished runs under {args.runs}", file=sys.stderr)
            continue
        per_seed = []
        for run in runs:
            sc = _scenario(run, args.overrides)
            base_sc = base_sc or _with(sc, ["comm.variant=protocol"])
            # one evaluation per run and settings, kept beside the run (rows finish apart)
            tag = "_".join([str(args.episodes), str(args.seed), "unreached",
                            *args.overrides]).replace("/", "_")
            cache = run / f"table-{hashlib.sha256(tag.encode()).hexdigest()[:12]}.json"
            if cache.exists() and json.loads(cache.read_text()).get("tag") == tag:
                stats: dict[str, Any] = json.loads(cache.read_text())
            else:
                pol = load(run)
                stats = {m: eval_pilot(pol, _with(sc, [f"reward.mode={m}"]), args.episodes,
                                       args.seed) for m in MODES}
                stats["run"], stats["tag"] = str(run), tag
                cache.write_text(json.dumps(stats) + "\n")
            t_cache = run / f"timing-cpu-{args.timing_episodes}.json"
            if t_cache.exists():
                stats["timing"] = json.loads(t_cache.read_text())
            else:
                stats["timing"] = timing(load(run), sc, args.timing_episodes, args.seed)
                t_cache.write_text(json.dumps(stats["timing"]) + "\n")
            per_seed.append(stats)
            print(f"{run.name}: success {stats['default']['success_rate']:.3f} comm "
                  f"{stats['default']['comm_failure_rate']:.3f}", file=sys.stderr)
        out["rows"][row] = per_seed
    assert base_sc is not None, "no runs found"
    for ref in ("greedy", "slot"):
        out["rows"][ref] = [{m: eval_pilot(ref, _with(base_sc, [f"reward.mode={m}"]),
                                           args.episodes, args.seed) for m in MODES}]
    out["pairs"] = _pairs(out["rows"])
    if args.json is not None:
        args.json.write_text(json.dumps(out) + "\n")
    print(table(out["rows"]))
    print()
    print(pairs_table(out["pairs"]))
    return 0


def _pairs(rows: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """McNemar on success, collision and comm failure: each row against ppo-exp, same seed
    index and same episodes (references pair with every seed of ppo-exp)."""
    if "ppo-exp" not in rows:
        return []
    ref = rows["ppo-exp"]
    res = []
    for name, runs in rows.items():
        if name == "ppo-exp":
            continue
        for what, code in (("success", Outcome.SUCCESS), ("collision", Outcome.COLLISION),
                           ("comm_failure", Outcome.COMM_FAILURE)):
            a: list[int] = []
            b: list[int] = []
            for k, r in enumerate(ref):
                if len(runs) > 1 and k >= len(runs):
                    break
                other = runs[k if len(runs) > 1 else 0]
                a += other["default"]["outcome"]
                b += r["default"]["outcome"]
            bb, cc, pv = paired(a, b, int(code))
            res.append({"row": name, "what": what, "row_only": bb, "ppo_exp_only": cc,
                        "p": pv, "pairs": len(a)})
    return res


def table(rows: dict[str, list[dict[str, Any]]]) -> str:
    """The markdown table: Gamma both modes (mean +- 95 % over seeds), T, rates with
    Wilson 95 % over all episodes, success, transmissions per step."""
    head = ("| row | seeds | Γ paper | Γ default | T all decisions (ms / 200 steps) | "
            "T deployed latency | inference | r_coll % [95 %] | r_fail % [95 %] | "
            "success % | tx / step | unreached % |")
    lines = [head, "|" + "---|" * 12]
    for name, runs in rows.items():
        g = {m: _mean_ci([r[m]["return_mean"] for r in runs]) for m in MODES}
        oc = np.concatenate([r["default"]["outcome"] for r in runs])
        n = oc.size

        def rate(code: int, arr: np.ndarray = oc, total: int = n) -> str:
            k = int(np.sum(arr == code))
            lo, hi = wilson(k, total)
            return f"{100 * k / total:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"

        tm = [r["timing"] for r in runs if "timing" in r]
        t_all = (f"{np.mean([t['all_decisions_ms'] for t in tm]):.1f}" if tm else "—")
        t_lat = (f"{np.mean([t['latency_ms'] for t in tm]):.1f}" if tm else "—")
        t_inf = (f"{np.mean([t['inference_ms'] for t in tm]):.1f}" if tm else "—")
        tx = np.mean([r["default"]["transmissions_per_step"] for r in runs])
        un = [r["default"].get("unreached_share") for r in runs]
        un_s = f"{100 * np.mean(un):.1f}" if all(u is not None for u in un) else "—"
        succ = 100 * float(np.mean(oc == Outcome.SUCCESS))

        def ci(m: str, g: dict[str, tuple[float, float]] = g) -> str:
            mean, half = g[m]
            return f"{mean:,.1f}" + ("" if math.isnan(half) else f" ± {half:,.1f}")

        lines.append(f"| {name} | {len(runs)} | {ci('paper')} | {ci('default')} | {t_all} | "
                     f"{t_lat} | {t_inf} | {rate(Outcome.COLLISION)} | "
                     f"{rate(Outcome.COMM_FAILURE)} | {succ:.1f} | {tx:.2f} | {un_s} |")
    return "\n".join(lines)


def pairs_table(pairs: list[dict[str, Any]]) -> str:
    """The paired tests as markdown."""
    lines = ["| row vs ppo-exp | outcome | row only | ppo-exp only | exact McNemar p | pairs |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {p['row']} | {p['what']} | {p['row_only']} | {p['ppo_exp_only']} | "
              f"{p['p']:.3g} | {p['pairs']} |" for p in pairs]
    return "\n".join(lines)



if __name__ == "__main__":
    sys.exit(main())
