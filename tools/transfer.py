"""Transfer of the shipped policy and the slot controller from the kinematic model to JSBSim.

    python tools/transfer.py [--seeds 20] [--task keep]

Flies every seed in lockstep SITL on both backends with both pilots and prints, per backend
and pilot, the success rate, collisions, outcomes and the mean formation error.
"""

from __future__ import annotations

import argparse
import collections
import tempfile
from pathlib import Path

import numpy as np

from leader_brain.runtime.policy import DEFAULT_POLICY_DIR
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.backends import BACKENDS
from swarm_sitl.config import load_scenario


def main() -> None:
    """Fly the grid and print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--task", default="keep")
    args = parser.parse_args()
    sc = load_scenario(args.task)
    pilots = {"policy": {"policy": str(DEFAULT_POLICY_DIR)}, "slot": {"controller": "slot"}}
    with tempfile.TemporaryDirectory() as tmp:
        for backend in BACKENDS:
            for pilot, how in pilots.items():
                outcomes: collections.Counter[str] = collections.Counter()
                errors, collisions, fails = [], 0, 0
                for seed in range(args.seeds):
                    spec = FlightSpec(scenario=sc, seed=seed, gcs_url="udpout:127.0.0.1:9",
                                      log_dir=Path(tmp) / f"{backend}-{pilot}-{seed}",
                                      backend=backend, **how)
                    flight = fly(spec)
                    if not flight.result.ok or flight.summary is None:
                        fails += 1
                        outcomes["process died"] += 1
                        print(f"  {backend} {pilot} seed {seed}: {flight.result.message}")
                        continue
                    s = flight.summary
                    outcomes[s["outcome"]] += 1
                    collisions += s["collisions"]
                    errors.append(s["formation_error_mean_m"])
                n = args.seeds
                print(f"{args.task} {backend:9s} {pilot:6s}: success {outcomes['success']}/{n} "
                      f"({100 * outcomes['success'] / n:.0f} %), collisions {collisions}, "
                      f"formation error mean {np.mean(errors) if errors else float('nan'):.2f} m"
                      f", outcomes {dict(outcomes)}", flush=True)


if __name__ == "__main__":
    main()
