"""Transfer of a policy and the slot controller from the env to lockstep SITL, per backend.

    python tools/transfer.py [--seeds 20] [--task keep] [--policy PATH] [--backend B]
                             [--pilot policy|slot] [--autopilot native|arduplane|px4 ...]
                             [--set SECTION.FIELD=VALUE ...]

Flies every seed in lockstep SITL with both pilots (or ``--pilot``; the policy defaults to the
task's shipped one), behind each ``--autopilot`` (default native), and prints, per backend,
autopilot and pilot, the success rate, collisions, outcomes and the mean
formation error in SITL beside the env's on the same episodes (SITL seed s flies the env's
first episode for seed s), and every seed whose outcome differs between the two.
"""

from __future__ import annotations

import argparse
import collections
import tempfile
from pathlib import Path

import numpy as np

from follower_firmware.autopilot import AUTOPILOTS
from leader_brain.commands.eval import controller_act_fn, policy_act_fn
from leader_brain.learning.core import FormationCore
from leader_brain.learning.evaluate import evaluate
from leader_brain.learning.jsbsim_core import JsbsimCore
from leader_brain.runtime.policy import shipped_policy_dir
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.backends import BACKENDS
from swarm_sitl.model.config import load_scenario

CORES = {"kinematic": FormationCore, "jsbsim": JsbsimCore}


def main() -> None:
    """Fly the grid and print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--task", default="keep")
    parser.add_argument("--policy", default=None, help="default: the task's shipped policy")
    parser.add_argument("--backend", choices=BACKENDS, action="append",
                        help="repeatable (default: every backend)")
    parser.add_argument("--pilot", action="append", choices=("policy", "slot"), default=None)
    parser.add_argument("--autopilot", action="append", choices=AUTOPILOTS, default=None)
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                        help="scenario override, as swarm eval's (repeatable)")
    args = parser.parse_args()
    sc = load_scenario(args.task, args.set)
    policy = args.policy or str(shipped_policy_dir(args.task))
    # A fresh pilot per episode: a task baseline keeps its plan between calls.
    pilots = {"policy": ({"policy": policy}, lambda: policy_act_fn(policy, sc)[0]),
              "slot": ({"controller": "slot"}, lambda: controller_act_fn("slot", sc)[0])}
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    with tempfile.TemporaryDirectory() as tmp:
        for backend in args.backend or BACKENDS:
            for autopilot, pilot in [(a, p) for a in args.autopilot or ["native"]
                                     for p in pilots if args.pilot is None or p in args.pilot]:
                how, make_act = pilots[pilot]
                outcomes: collections.Counter[str] = collections.Counter()
                env_outcomes: collections.Counter[str] = collections.Counter()
                errors, collisions, differ = [], 0, []
                for seed in seeds:
                    env = evaluate(make_act(), sc, 1, seed, make_core=CORES[backend]).stats
                    env_out = next(k[: -len("_rate")] for k in ("success_rate",
                                   "collision_rate", "comm_failure_rate", "obstacle_hit_rate",
                                   "timeout_rate") if env[k] > 0)
                    env_outcomes[env_out] += 1
                    spec = FlightSpec(scenario=sc, seed=seed, gcs_url="udpout:127.0.0.1:9",
                                      log_dir=Path(tmp) / f"{backend}-{autopilot}-{pilot}"
                                      f"-{seed}",
                                      backend=backend, autopilot=autopilot, **how)
                    flight = fly(spec)
                    if not flight.result.ok or flight.summary is None:
                        outcomes["process died"] += 1
                        print(f"  {backend} {autopilot} {pilot} seed {seed}: "
                              f"{flight.result.message}")
                        continue
                    s = flight.summary
                    outcomes[s["outcome"]] += 1
                    collisions += s["collisions"]
                    errors.append(s["formation_error_mean_m"])
                    if s["outcome"] != env_out:
                        differ.append(f"seed {seed}: env {env_out}, SITL {s['outcome']} "
                                      f"({s['failsafe_events']} failsafe events)")
                n = args.seeds
                print(f"{args.task} {backend:9s} {autopilot:9s} {pilot:6s}: SITL success "
                      f"{outcomes['success']}/{n}"
                      f", collisions {collisions}, formation error mean "
                      f"{np.mean(errors) if errors else float('nan'):.2f} m, outcomes "
                      f"{dict(outcomes)}; env {dict(env_outcomes)}", flush=True)
                for line in differ:
                    print(f"  {line}", flush=True)


if __name__ == "__main__":
    main()
