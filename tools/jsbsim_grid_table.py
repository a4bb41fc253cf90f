"""The JSBSim envelope as one table: ``tools/jsbsim_point.py`` outputs, one per point, read
back in grid order, each pilot's paired comparison with its verdict on the 5-point target.

    python tools/jsbsim_grid_table.py runs/grid-ref/*.json [--margin 5]

A verdict (``robustness.target_verdict``) reads the Newcombe 95 % interval of JSBSim -
kinematic (percentage points):
*shown* when its lower end is at least -margin, *contradicted* when its upper end is below
-margin, otherwise *consistent* (the observed difference is at least -margin) or *cannot
tell*. The interval is recomputed from the counts. Prints the markdown table, then one count
line per pilot.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

from leader_brain.learning.robustness import newcombe_paired, target_verdict

OUTCOMES = {"collision": "coll", "comm_failure": "comm", "obstacle_hit": "obst",
            "timeout": "t/o"}


def failures(counts: dict[str, int]) -> str:
    """``comm 3, t/o 1`` for a backend's failure counts, ``-`` for none."""
    text = ", ".join(f"{OUTCOMES[k]} {v}" for k, v in counts.items() if v)
    return text or "-"


def main() -> int:
    """Print the table of the given point files."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("files", nargs="+", type=Path)
    ap.add_argument("--margin", type=float, default=5.0, help="the target, in points")
    args = ap.parse_args()
    print("| point | pilot | episodes | kinematic % | JSBSim % | only kinematic / only JSBSim "
          "| McNemar p | JSBSim - kinematic [95 % CI] | target | failures, kinematic / JSBSim "
          "| FDMs diverged |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    tally: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
    for path in sorted(args.files):
        try:
            row = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            sys.exit(f"{path}: not a jsbsim_point.py output ({exc})")
        pilots = [k for k, v in row.items() if isinstance(v, dict) and "episodes" in v]
        for p in pilots:
            r = row[p]
            # Recomputed from the counts: outputs before newcombe_paired took phi's
            # correction carry an interval a few hundredths of a point narrower.
            n, ok, oj = r["episodes"], r["only_kinematic"], r["only_jsbsim"]
            both = r["kinematic"] - ok
            lo, hi = (100 * x for x in newcombe_paired(both, ok, oj, n - both - ok - oj))
            d = r["jsbsim_minus_kinematic_pct"]
            v = target_verdict(d, lo, hi, args.margin)
            tally[p][v] += 1
            fail = r["failures"]
            print(f"| `{row['point']}` | {p} | {r['episodes']} | {r['kinematic_pct']:.1f} "
                  f"| {r['jsbsim_pct']:.1f} | {r['only_kinematic']} / {r['only_jsbsim']} "
                  f"| {r['mcnemar_p']:.3f} | {d:+.1f} [{lo:+.1f}, {hi:+.1f}] | {v} "
                  f"| {failures(fail['kinematic'])} / {failures(fail['jsbsim'])} "
                  f"| {r['fdm_diverged']} |")
    for p, counts in tally.items():
        print(f"\n{p}: " + ", ".join(f"{v} {n}" for v, n in counts.most_common()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
