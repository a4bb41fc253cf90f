"""Summarize ``tools/compare.sh`` runs: mean +- std across seeds per algorithm, and eps."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np


def main(out: Path) -> None:
    """Print one row per algorithm found under ``out``."""
    algos = sorted({p.name.rsplit("-s", 1)[0] for p in out.glob("*.eval.json")})
    for algo in algos:
        evals = [json.loads(p.read_text()) for p in sorted(out.glob(f"{algo}-s*.eval.json"))]
        col = {k: np.array([e[k] for e in evals]) for k in
               ("success_rate", "return_mean", "collision_rate", "comm_failure_rate")}
        per_seed = ", ".join(f"{x:.3f}" for x in col["success_rate"])
        print(f"{algo:9s} n={len(evals)} success {col['success_rate'].mean():.3f} "
              f"+- {col['success_rate'].std():.3f} ({per_seed})  return "
              f"{col['return_mean'].mean():.2f} +- {col['return_mean'].std():.2f}  collision "
              f"{100 * col['collision_rate'].mean():.2f}%  comm failure "
              f"{100 * col['comm_failure_rate'].mean():.2f}%")
        if algo == "ppo-exp":
            for metrics in sorted(out.glob("ppo-exp-s*/metrics.csv")):
                eps = np.array([float(r["eps"]) for r in csv.DictReader(metrics.open())])
                tail = eps[-100:]
                print(f"    eps {metrics.parent.name}: last 100 updates mean {tail.mean():.3f}"
                      f" median {np.median(tail):.3f}")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
