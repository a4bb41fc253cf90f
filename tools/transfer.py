"""Transfer of the shipped policy and the slot controller from the kinematic model to JSBSim.

    python tools/transfer.py [--seeds 20] [--task keep] [--backend B] [--pilot P]
                             [--autopilot native|arduplane|px4 ...]

Flies every seed in lockstep SITL on both backends (or ``--backend``) with both pilots (or
``--pilot``), behind each ``--autopilot`` (default native), and prints, per backend,
autopilot and pilot, the success rate, collisions, outcomes and the mean formation error.
"""

from __future__ import annotations

import argparse
import collections
import tempfile
from pathlib import Path

import numpy as np

from follower_firmware.autopilot import AUTOPILOTS
from leader_brain.runtime.policy import shipped_policy_dir
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.backends import BACKENDS
from swarm_sitl.config import load_scenario


def main() -> None:
    """Fly the grid and print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--task", default="keep")
    parser.add_argument("--backend", action="append", choices=BACKENDS, default=None)
    parser.add_argument("--pilot", action="append", choices=("policy", "slot"), default=None)
    parser.add_argument("--autopilot", action="append", choices=AUTOPILOTS, default=None)
    args = parser.parse_args()
    sc = load_scenario(args.task)
    pilots = {"policy": {"policy": str(shipped_policy_dir(args.task))},
              "slot": {"controller": "slot"}}
    pilots = {k: v for k, v in pilots.items() if args.pilot is None or k in args.pilot}
    grid = [(b, a, p) for b in args.backend or BACKENDS for a in args.autopilot or ["native"]
            for p in pilots]
    with tempfile.TemporaryDirectory() as tmp:
        for backend, autopilot, pilot in grid:
            how = pilots[pilot]
            outcomes: collections.Counter[str] = collections.Counter()
            errors, collisions, fails = [], 0, 0
            for seed in range(args.seeds):
                spec = FlightSpec(scenario=sc, seed=seed, gcs_url="udpout:127.0.0.1:9",
                                  log_dir=Path(tmp) / f"{backend}-{autopilot}-{pilot}-{seed}",
                                  backend=backend, autopilot=autopilot, **how)
                flight = fly(spec)
                if not flight.result.ok or flight.summary is None:
                    fails += 1
                    outcomes["process died"] += 1
                    print(f"  {backend} {autopilot} {pilot} seed {seed}: "
                          f"{flight.result.message}")
                    continue
                s = flight.summary
                outcomes[s["outcome"]] += 1
                collisions += s["collisions"]
                errors.append(s["formation_error_mean_m"])
            n = args.seeds
            print(f"{args.task} {backend:9s} {autopilot:9s} {pilot:6s}: "
                  f"success {outcomes['success']}/{n} "
                  f"({100 * outcomes['success'] / n:.0f} %), collisions {collisions}, "
                  f"formation error mean {np.mean(errors) if errors else float('nan'):.2f} m"
                  f", outcomes {dict(outcomes)}", flush=True)


if __name__ == "__main__":
    main()
