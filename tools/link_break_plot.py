"""One episode of a ``tools/link_break.py --npz`` run on both backends: one follower's
airspeed, the speed command the leader sends it, and its link's distance against d_com.

    python tools/link_break_plot.py /tmp/minus4.npz --seed 777004 --episode 7 --pair 0 1 \\
        --d-com 26 --out docs/link_break.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display on the machines this runs on
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DT_S = 0.5
"""the keep scenario's decision step"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("npz", type=Path)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--episode", type=int, required=True)
    ap.add_argument("--pair", type=int, nargs=2, required=True, metavar=("PARENT", "FOLLOWER"))
    ap.add_argument("--d-com", type=float, required=True)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    z = np.load(args.npz)
    col = {str(name): k for k, name in enumerate(z["fields"])}
    parent, uav = args.pair
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 7.5), sharex=True)
    for backend, color in (("kinematic", "tab:blue"), ("jsbsim", "tab:red")):
        log = z[f"{backend}_{args.seed}_log"][:, args.episode]
        n = int(z[f"{backend}_{args.seed}_lengths"][args.episode])
        rec = log[:n]
        t = DT_S * np.arange(1, n + 1)
        axes[0].plot(t, rec[:, uav, col["airspeed"]], color=color, label=f"{backend} airspeed")
        if backend == "jsbsim":
            axes[0].fill_between(t, rec[:, uav, col["airspeed_min"]],
                                 rec[:, uav, col["airspeed_max"]], color=color, alpha=0.2,
                                 lw=0, label="jsbsim airspeed, range within the step")
            axes[0].plot(t, rec[:, uav, col["speed_ref"]], color="k", lw=0.8, ls="--",
                         label="jsbsim firmware's reference speed")
        axes[1].step(t, rec[:, uav, col["a_v_cmd"]], where="pre", color=color, label=backend)
        d = np.hypot(rec[:, uav, col["x"]] - rec[:, parent, col["x"]],
                     rec[:, uav, col["y"]] - rec[:, parent, col["y"]])
        axes[2].plot(t, d, color=color, label=backend)
    axes[0].set_ylabel("airspeed, m/s")
    axes[0].legend(fontsize=7, loc="lower left")
    axes[1].set_ylabel("a_v command, m/s²")
    axes[1].legend(fontsize=7)
    axes[2].axhline(args.d_com, color="k", lw=0.8, ls=":", label="d_com")
    axes[2].set_ylabel(f"distance {parent}-{uav}, m")
    axes[2].set_xlabel("time, s")
    axes[2].legend(fontsize=7)
    fig.suptitle(f"seed {args.seed}, episode {args.episode}: follower {uav}", fontsize=10)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
