"""Plot one turbulence draw: the wind at one UAV against time, as both backends fly it.

    python tools/turbulence_plot.py --out docs/turbulence-draw.png

Flies UAV ``--node`` of the SITL episode of ``--seed`` on the kinematic backend (the wind
its step adds to the air velocity) and on the JSBSim backend (the total wind JSBSim's
atmosphere blew on the x8 during each step, read back from the FDM), level and straight, and
draws the east and north components of both on one time axis, with the steady wind.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from swarm_sitl.backends import make_backend
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.scenario import sitl_episode

FT_M = 0.3048
DEFAULT_AIR = ("disturbance.turbulence='moderate'", "disturbance.wind_x_mps=-3")


def draw(overrides: list[str], seed: int, node: int, steps: int) -> dict[str, np.ndarray]:
    """Time and the (east, north) wind of both backends, ``(steps, 2)`` each."""
    sc = load_scenario("keep", overrides)
    episode = sitl_episode(sc, seed)
    kin = make_backend("kinematic", sc, episode, node)
    fdm = make_backend("jsbsim", sc, episode, node)
    kin_wind, fdm_wind = [], []
    for _ in range(steps):
        kin.draw()
        fdm.draw()
        kin_wind.append(kin._eta[0, 0, :2].copy())
        fdm.advance((0.0, 0.0), fdm.params)
        fdm_wind.append([fdm.fdm["atmosphere/total-wind-east-fps"] * FT_M,
                         fdm.fdm["atmosphere/total-wind-north-fps"] * FT_M])
    noise = episode.setup.noise
    return {"t_s": np.arange(steps) * sc.model.dt_s, "kinematic": np.asarray(kin_wind),
            "jsbsim": np.asarray(fdm_wind),
            "mean": np.array([noise.mean_x_mps[0], noise.mean_y_mps[0]])}


def main() -> None:
    """Draw the plot."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/turbulence-draw.png"))
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--node", type=int, default=2)
    ap.add_argument("--steps", type=int, default=200, help="decision steps (0.5 s each)")
    ap.add_argument("--set", dest="overrides", action="append",
                    help="scenario override, repeatable (default: moderate turbulence and "
                    "3 m/s from the east)")
    args = ap.parse_args()
    args.overrides = args.overrides or list(DEFAULT_AIR)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = draw(args.overrides, args.seed, args.node, args.steps)
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(9, 5.5))
    for k, (ax, name) in enumerate(zip(axes, ("east", "north"), strict=True)):
        ax.step(d["t_s"], d["kinematic"][:, k], where="post", lw=2.5, alpha=0.5,
                label="kinematic model")
        ax.plot(d["t_s"], d["jsbsim"][:, k], ".", ms=3, color="k", label="JSBSim (x8)")
        ax.axhline(d["mean"][k], color="grey", ls="--", lw=1, label="steady wind")
        ax.set_ylabel(f"wind {name}, m/s")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].set_xlabel("time, s")
    fig.suptitle(f"one turbulence draw at UAV {args.node}, seed {args.seed}: "
                 + ", ".join(args.overrides), fontsize=9)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    gap = float(np.abs(d["kinematic"] - d["jsbsim"]).max())
    print(f"{args.out}: {args.steps} steps; largest difference between backends {gap:.2e} m/s")


if __name__ == "__main__":
    main()
