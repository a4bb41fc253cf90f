"""``swarm plot curves RUN... --out curves.png``: learning curves and the epsilon trace.

Runs are grouped by the algorithm recorded in their ``config.toml``; each group is drawn as
the mean over its seeds with a band of +-1 standard deviation (paper Figure 7a), on a
common env-step grid. A second panel shows success rate, a third PPO-Exp's epsilon per
update (Figure 7b).
"""

from __future__ import annotations

import argparse
import csv
import tomllib
from pathlib import Path

import numpy as np

from leader_brain.errors import UserError


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``plot`` subcommand."""
    p = sub.add_parser("plot", help="plot training runs", description=__doc__)
    kinds = p.add_subparsers(dest="kind", required=True, metavar="KIND")
    c = kinds.add_parser("curves", help="learning curves with seed bands and the eps trace")
    c.add_argument("runs", nargs="+", type=Path, help="run folders")
    c.add_argument("--out", type=Path, required=True, help="PNG file to write")
    c.add_argument("--smooth", type=int, default=5, help="moving-average window in updates")
    c.set_defaults(func=run)


def read_run(run_dir: Path) -> tuple[str, dict[str, np.ndarray]]:
    """(algo, metrics columns as float arrays) of one run folder."""
    try:
        algo = tomllib.loads((run_dir / "config.toml").read_text())["train"]["algo"]
        with open(run_dir / "metrics.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
    except (FileNotFoundError, KeyError, tomllib.TOMLDecodeError) as exc:
        raise UserError(f"{run_dir}: not a training run folder ({exc})") from exc
    if not rows:
        raise UserError(f"{run_dir}: metrics.csv has no rows yet")
    cols = {k: np.array([float(r[k]) if r[k] not in ("", None) else np.nan for r in rows])
            for k in rows[0]}
    return algo, cols


def _smooth(y: np.ndarray, k: int) -> np.ndarray:
    if k <= 1:
        return y
    out = np.empty_like(y)
    for i in range(len(y)):
        w = y[max(0, i - k + 1): i + 1]
        w = w[np.isfinite(w)]
        out[i] = w.mean() if len(w) else np.nan
    return out


def _band(runs: list[dict[str, np.ndarray]], key: str, k: int,
          grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ys = []
    for r in runs:
        y = _smooth(r[key], k)
        ok = np.isfinite(y)
        ys.append(np.interp(grid, r["env_steps"][ok], y[ok], right=np.nan) if ok.any()
                  else np.full_like(grid, np.nan))
    arr = np.array(ys)
    return np.nanmean(arr, axis=0), np.nanstd(arr, axis=0)


def run(args: argparse.Namespace) -> int:
    """Draw the figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[dict[str, np.ndarray]]] = {}
    for d in args.runs:
        algo, cols = read_run(d)
        groups.setdefault(algo, []).append(cols)
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.5))
    for algo, runs in sorted(groups.items()):
        end = min(r["env_steps"][-1] for r in runs)
        grid = np.linspace(min(r["env_steps"][0] for r in runs), end, 200)
        for ax, key in zip(axes[:2], ("return_mean", "success"), strict=True):
            mean, std = _band(runs, key, args.smooth, grid)
            ax.plot(grid, mean, label=f"{algo} (n={len(runs)})")
            ax.fill_between(grid, mean - std, mean + std, alpha=0.25)
        if algo == "ppo-exp":
            for i, r in enumerate(runs):
                axes[2].plot(r["env_steps"], r["eps"], lw=1, label=f"seed run {i + 1}")
    axes[0].set(title="training return (unscaled)", xlabel="env steps", ylabel="return")
    axes[1].set(title="training success rate", xlabel="env steps", ylabel="success")
    axes[2].set(title="PPO-Exp clip epsilon", xlabel="env steps", ylabel="eps")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out} ({', '.join(f'{a}: {len(r)} runs' for a, r in groups.items())})")
    return 0
