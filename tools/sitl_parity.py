"""Fly policies in lockstep SITL against the env on the same seeds, and T as deployed.

    python tools/sitl_parity.py --policy dec=runs/dec --policy pro=runs/pro:direct \
        --policy central=default --seeds 10 --out /tmp/parity

Each ``NAME=PATH[:VARIANT]`` is flown on seeds 0..N-1 (``VARIANT`` the scenario's
``comm.variant``, ``protocol`` by default) with the env's end-on rule
(``leader_brain.sitl.parity.fly_vs_env``). Printed per policy: how many seeds end with the
env's outcome, and with its step count too, the largest position gap, and T per 200-step
episode from the hosts' own CPU times in the same run: all decisions summed over hosts, the
per-step latency as deployed (the slowest host of each step) and the forward passes alone;
then every policy's T over the first one's (list the centralized one first for the dec /
central ratio). ``--json`` writes every flight's row.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from leader_brain.runtime.policy import resolve_policy_dir
from leader_brain.sitl.parity import fly_vs_env
from swarm_sitl.model.config import load_scenario

T_KEYS = ("all_decisions_ms", "latency_ms", "inference_ms")


def main(argv: list[str] | None = None) -> int:
    """Fly every policy on every seed; print the parity counts and T."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--policy", action="append", required=True, metavar="NAME=PATH[:VARIANT]")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    rows: dict[str, list[dict[str, Any]]] = {}
    for spec in args.policy:
        name, _, rest = spec.partition("=")
        path, _, variant = rest.partition(":")
        sc = load_scenario("keep", [f"comm.variant={variant or 'protocol'}"])
        policy = resolve_policy_dir(path, "keep")
        rows[name] = []
        for seed in range(args.seeds):
            r = fly_vs_env(policy, sc, seed, args.out / name / f"seed{seed}")
            r.pop("summary")
            rows[name].append(r)
            print(f"{name} seed {seed}: env {r['env_outcome']} in {r['env_steps']}, "
                  f"sitl {r['sitl_outcome']} in {r['sitl_steps']}, "
                  f"gap {r['max_position_gap_m']:.2e} m", flush=True)
    print("\n| policy | hosts | same outcome | same outcome and steps | largest gap (m) | "
          "T all decisions (CPU ms / 200 steps) | T deployed latency | T inference |")
    print("|---|---|---|---|---|---|---|---|")
    means: dict[str, dict[str, float]] = {}
    for name, rs in rows.items():
        same = sum(r["sitl_outcome"] == r["env_outcome"] for r in rs)
        both = sum(r["sitl_outcome"] == r["env_outcome"] and r["sitl_steps"] == r["env_steps"]
                   for r in rs)
        means[name] = {k: float(np.mean([r[k] for r in rs])) for k in T_KEYS}
        m = means[name]
        print(f"| {name} | {rs[0]['hosts']:.0f} | {same}/{len(rs)} | {both}/{len(rs)} | "
              f"{max(r['max_position_gap_m'] for r in rs):.1e} | "
              f"{m['all_decisions_ms']:.1f} | {m['latency_ms']:.1f} | {m['inference_ms']:.1f} |")
    first = next(iter(means))
    for name in list(means)[1:]:
        ratio = ", ".join(f"{k} {means[name][k] / means[first][k]:.2f}x" for k in T_KEYS)
        print(f"T {name} / {first}: {ratio}")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
