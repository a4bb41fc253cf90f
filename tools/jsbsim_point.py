"""One robustness grid point on both backends over several seeds: each pilot's success on the
kinematic model and on JSBSim over the same episodes, and the paired comparison.

    python tools/jsbsim_point.py "latency 150 ms, crosswind 4 m/s, moderate turbulence" \\
        --pilot default --pilot slot --batch 777001:10 --batch 777002:40 ...

Each ``--batch SEED:EPISODES`` is what ``swarm eval --robustness --episodes EPISODES --seed
SEED`` flies at that point (``run_grid`` on that point alone, so no other point is flown);
JSBSim runs with ``--workers`` worker processes. Prints one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Callable
from functools import partial

from leader_brain.commands.eval import pilot_factory
from leader_brain.learning import robustness
from leader_brain.learning.core import FormationCore
from leader_brain.learning.jsbsim_core import JsbsimCore
from leader_brain.learning.mcnemar import mcnemar_exact
from swarm_sitl.model.config import ConfigError, Scenario


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("point", help="the grid point's label, as `swarm eval --robustness` prints it")
    ap.add_argument("--grid", default=None, help="grid file (default: the task's)")
    ap.add_argument("--task", default="keep")
    ap.add_argument("--pilot", action="append", required=True)
    ap.add_argument("--batch", action="append", required=True, metavar="SEED:EPISODES")
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args()
    try:
        grid, point = robustness.grid_point(args.task, args.point, args.grid)
    except ConfigError as exc:
        sys.exit(str(exc))
    pilots = {spec: pilot_factory(spec, False) for spec in args.pilot}
    backends: dict[str, Callable[[Scenario, int], FormationCore]] = {
        "kinematic": FormationCore, "jsbsim": partial(JsbsimCore, workers=args.workers)}
    per_episode: dict[str, dict[str, list[int]]] = {b: {p: [] for p in pilots} for b in backends}
    wall: dict[str, float] = dict.fromkeys(backends, 0.0)
    diverged = dict.fromkeys(pilots, 0)
    outcomes = ("collision", "comm_failure", "obstacle_hit", "timeout")
    failures = {b: {p: dict.fromkeys(outcomes, 0) for p in pilots} for b in backends}
    for batch in args.batch:
        seed, episodes = (int(x) for x in batch.split(":"))
        g = dataclasses.replace(grid, episodes=episodes, seed=seed, points=(point,))
        for backend, make_core in backends.items():
            t0 = time.monotonic()
            row = robustness.run_grid(g, pilots, make_core=make_core)[0]
            wall[backend] += time.monotonic() - t0
            for p in pilots:
                per_episode[backend][p] += row[p]["success_per_episode"]
                diverged[p] += row[p].get("fdm_diverged", 0)
                for o in outcomes:
                    failures[backend][p][o] += round(row[p][f"{o}_rate"] * episodes)
            print(f"seed {seed} x {episodes} on {backend}: "
                  + ", ".join(f"{p} {sum(row[p]['success_per_episode'])}" for p in pilots),
                  file=sys.stderr, flush=True)
    out: dict[str, object] = {"point": args.point, "batches": args.batch,
                              "wall_s": {b: round(w, 1) for b, w in wall.items()}}
    for p in pilots:
        kin, fdm = per_episode["kinematic"][p], per_episode["jsbsim"][p]
        n = len(kin)
        both = sum(k and f for k, f in zip(kin, fdm, strict=True))
        only_kin, only_fdm = sum(kin) - both, sum(fdm) - both
        neither = n - both - only_kin - only_fdm
        lo, hi = robustness.newcombe_paired(both, only_kin, only_fdm, neither)
        out[p] = {"episodes": n, "kinematic": sum(kin), "jsbsim": sum(fdm),
                  "kinematic_pct": round(100 * sum(kin) / n, 1),
                  "jsbsim_pct": round(100 * sum(fdm) / n, 1),
                  "only_kinematic": only_kin, "only_jsbsim": only_fdm,
                  "mcnemar_p": round(mcnemar_exact(only_kin, only_fdm), 4),
                  "jsbsim_minus_kinematic_pct": round(100 * (sum(fdm) - sum(kin)) / n, 1),
                  "ci95_pct": [round(100 * lo, 1), round(100 * hi, 1)],
                  "fdm_diverged": diverged[p],
                  "failures": {b: failures[b][p] for b in backends}}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
