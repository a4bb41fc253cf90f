"""Is the wind's side a property of the flight? Two checks of the east-west mirror symmetry.

    python tools/mirror_check.py fdm
    python tools/mirror_check.py sides --episodes 6000 --seed 555001

``fdm``: one x8 behind its loops, flown 100 s north from the same start under random commands
and gusts, once as drawn and once mirrored (the steady wind's and the gusts' east part and
the roll commands negated). A mirror-symmetric airframe and loop set give ``x -> -x``,
``y -> y``, ``phi -> -phi`` and the same airspeed; prints the largest departures.

``sides``: the kinematic model with slot at the two short-range moderate corners
(``wind_x_mps`` -4 and +4), successes out of ``--episodes`` from ``--seed``. The scenario, the
air, the radio and slot are symmetric if the two agree within sampling noise.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from leader_brain.commands.eval import pilot_factory
from leader_brain.learning.evaluate import evaluate
from swarm_sitl.model.config import load_scenario

CORNER = ('disturbance.turbulence="moderate"', "comm.d_com_m=26.0")
"""the short-range moderate corner, less its wind"""


def fdm_mirror(steps: int = 200, seed: int = 1) -> dict[str, float]:
    """The largest departures from the mirror image over ``steps`` decision steps."""
    from swarm_sitl.backends.jsbsim_fdm import JsbsimBackend, set_wind

    sc = load_scenario("keep", (*CORNER, "disturbance.wind_x_mps=4.0"))
    rng = np.random.default_rng(seed)
    # a wandering gust (east, north) and commands inside the scenario's limits
    gust = np.cumsum(rng.normal(0.0, 0.15, (steps, 2)), axis=0)
    command = np.stack([rng.uniform(-1.2, 1.2, steps), rng.uniform(-0.15, 0.15, steps)], axis=-1)
    tracks = {}
    for side in (1.0, -1.0):
        b = JsbsimBackend(sc, np.array([0.0, 0.0, math.pi / 2, 0.0, 15.0, 0.0]), (4.0 * side, 0.0))
        rows = []
        for k in range(steps):
            set_wind(b.fdm, (side * (4.0 + gust[k, 0]), float(gust[k, 1])))
            b.advance((float(command[k, 0]), side * float(command[k, 1])), b.params)
            rows.append(b.truth.copy())
        tracks[side] = np.array(rows)
    a, m = tracks[1.0], tracks[-1.0]
    return {"x_m": float(np.abs(a[:, 0] + m[:, 0]).max()),
            "y_m": float(np.abs(a[:, 1] - m[:, 1]).max()),
            "bank_deg": math.degrees(float(np.abs(a[:, 3] + m[:, 3]).max())),
            "airspeed_mps": float(np.abs(a[:, 4] - m[:, 4]).max()),
            "distance_flown_m": float(np.hypot(*(a[-1, :2] - a[0, :2])))}


def sides(episodes: int, seed: int) -> dict[float, int]:
    """Slot's successes on the kinematic model at ``wind_x_mps`` -4 and +4."""
    act = pilot_factory("slot", False)
    out = {}
    for wind in (-4.0, 4.0):
        sc = load_scenario("keep", (*CORNER, f"disturbance.wind_x_mps={wind}"))
        res = evaluate(act(sc), sc, episodes, seed)
        out[wind] = round(res.stats["success_rate"] * episodes)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("check", choices=("fdm", "sides"))
    ap.add_argument("--episodes", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=888001)
    args = ap.parse_args()
    print(fdm_mirror() if args.check == "fdm" else sides(args.episodes, args.seed))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
