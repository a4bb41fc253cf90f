"""Success against radio loss and latency, SITL (lockstep) and env side by side.

    python tools/radio_sweep.py [--sitl-seeds 20] [--env-episodes 1000] [--pilot slot]
                                [--pilot default] [--table loss|latency|agree] [--json FILE]

Tables (keep task): success against ``comm.loss_prob`` 0, 10, 20, 30 % and against
``comm.latency_s`` 0, 50, 100, 150, 200 ms (jitter 20 % of the latency), for the slot
controller and the shipped policy; ``agree`` is the agreement cell, 10 % loss with
100 +- 20 ms unless ``--agree-loss`` / ``--agree-latency-s`` say otherwise. SITL flies
seeds 0..n-1 in lockstep (each seed's episode is the env's first episode of that seed); in
the loss and latency tables the env runs ``swarm eval``'s
evaluation (seed 20000), in the agreement cell it flies the same episodes as the SITL (the
first of each seed 0..n-1). Each row prints both rates, their difference and the SITL's
Wilson 95 % interval. Run it under ``nice``: a SITL flight takes seconds.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from leader_brain.bridge import mission_from_scenario
from leader_brain.learning.evaluate import evaluate
from leader_brain.learning.robustness import wilson_interval
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.pilot import make_policy_pilot
from leader_brain.runtime.policy import load_policy, shipped_policy_dir
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import Scenario, load_scenario

LOSSES = (0.0, 0.1, 0.2, 0.3)
LATENCIES_S = (0.0, 0.05, 0.1, 0.15, 0.2)
JITTER_SHARE = 0.2
EVAL_SEED = 20000


def overrides(loss: float, latency_s: float) -> list[str]:
    """The ``--set`` strings of one cell."""
    return [f"comm.loss_prob={loss}", f"comm.latency_s={latency_s}",
            f"comm.jitter_s={round(JITTER_SHARE * latency_s, 6)}"]


def _pilot(sc: Scenario, pilot: str) -> Callable[[Any, Any], Any]:
    mission = mission_from_scenario(sc)
    act = (make_controller("slot", mission) if pilot == "slot"
           else make_policy_pilot(load_policy(shipped_policy_dir("keep")), mission))
    return lambda view, core: act(view)


def env_success(sc: Scenario, pilot: str, episodes: int) -> float:
    """Success rate of ``pilot`` in the env over ``episodes`` evaluation episodes."""
    return float(evaluate(_pilot(sc, pilot), sc, episodes, EVAL_SEED).stats["success_rate"])


def env_success_on_seeds(sc: Scenario, pilot: str, seeds: int) -> float:
    """Success rate of ``pilot`` in the env on the SITL's episodes: the first of each seed."""
    wins = sum(evaluate(_pilot(sc, pilot), sc, 1, seed).stats["success_rate"]
               for seed in range(seeds))
    return float(wins / seeds)


def sitl_success(sc: Scenario, pilot: str, seeds: int, tmp: Path) -> tuple[int, int]:
    """(successes, flights) of ``pilot`` in lockstep SITL over seeds 0..seeds-1."""
    how = {"controller": "slot"} if pilot == "slot" else {"policy": str(shipped_policy_dir("keep"))}
    wins = 0
    for seed in range(seeds):
        spec = FlightSpec(scenario=sc, seed=seed, gcs_url="udpout:127.0.0.1:9",
                          log_dir=tmp / f"{pilot}-{seed}", key_file=tmp / "swarm.key",
                          **how)  # type: ignore[arg-type]
        flight = fly(spec)
        if flight.summary is not None and flight.summary["outcome"] == "success":
            wins += 1
    return wins, seeds


def main() -> None:
    """Fly the cells and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sitl-seeds", type=int, default=20)
    parser.add_argument("--agree-seeds", type=int, default=100)
    parser.add_argument("--agree-loss", type=float, default=0.1,
                        help="the agreement cell's comm.loss_prob (default 0.1)")
    parser.add_argument("--agree-latency-s", type=float, default=0.1,
                        help="the agreement cell's comm.latency_s (default 0.1)")
    parser.add_argument("--env-episodes", type=int, default=1000)
    parser.add_argument("--pilot", action="append", choices=("slot", "default"))
    parser.add_argument("--table", action="append", choices=("loss", "latency", "agree"))
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    pilots = args.pilot or ["slot", "default"]
    cells: list[tuple[str, float, float]] = []
    for table in args.table or ["loss", "latency", "agree"]:
        if table == "loss":
            cells += [("loss", p, 0.0) for p in LOSSES]
        elif table == "latency":
            # the 0 ms cell is the loss table's 0 % cell when both are asked for
            cells += [("latency", 0.0, lat) for lat in LATENCIES_S
                      if lat > 0 or "loss" not in (args.table or ["loss"])]
        else:
            cells.append(("agree", args.agree_loss, args.agree_latency_s))
    rows = []
    print("table   pilot    loss  latency_ms  env_success  sitl_success  sitl_95%  diff_pts",
          flush=True)
    with tempfile.TemporaryDirectory() as tmp_dir:
        for table, loss, latency in cells:
            sc = load_scenario("keep", overrides(loss, latency))
            for pilot in pilots:
                if table == "agree" and pilot != "slot":
                    continue
                seeds = args.agree_seeds if table == "agree" else args.sitl_seeds
                env = (env_success_on_seeds(sc, pilot, seeds) if table == "agree"
                       else env_success(sc, pilot, args.env_episodes))
                wins, n = sitl_success(sc, pilot, seeds, Path(tmp_dir))
                lo, hi = wilson_interval(wins, n)
                row = {"table": table, "pilot": pilot, "loss_prob": loss,
                       "latency_s": latency, "jitter_s": JITTER_SHARE * latency,
                       "env_success": env,
                       "env_episodes": seeds if table == "agree" else args.env_episodes,
                       "sitl_successes": wins, "sitl_flights": n}
                rows.append(row)
                print(f"{table:7s} {pilot:7s} {loss:5.2f} {1000 * latency:10.0f} "
                      f"{100 * env:11.1f}% {wins:5d}/{n:<3d} {100 * wins / n:5.1f}% "
                      f"[{100 * lo:4.1f}, {100 * hi:5.1f}] {100 * (wins / n - env):+7.1f}",
                      flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
