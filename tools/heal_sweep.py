"""Kill each follower in turn mid-flight and count how often the survivors reach the target.

Lockstep SITL flights of the keep task, one at a time: for every pilot, every follower
(sysid 2..6) and every seed, the follower's process is SIGKILLed at ``--at`` seconds of
flight time (``swarm sitl --kill``), and the flight's own outcome (``flight_outcome``:
success needs the leader at the target with every survivor in contact) is counted.

    nice -n 10 python tools/heal_sweep.py --seeds 10 --pilots slot,policy
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections import Counter
from pathlib import Path

from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import load_scenario


def main() -> None:
    """Fly the sweep and print one row per pilot and victim, then the totals."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--at", type=float, default=15.0, help="flight time of the kill (s)")
    p.add_argument("--pilots", default="slot,policy",
                   help="comma-separated: slot (controller) and/or policy (the shipped one)")
    p.add_argument("--victims", default="2,3,4,5,6", help="comma-separated sysids to kill")
    p.add_argument("--json", type=Path, default=None, help="also write every flight here")
    args = p.parse_args()
    sc = load_scenario("keep")
    rows: list[dict[str, object]] = []
    for pilot in args.pilots.split(","):
        for victim in (int(v) for v in args.victims.split(",")):
            outcomes: Counter[str] = Counter()
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                with tempfile.TemporaryDirectory() as tmp:
                    spec = FlightSpec(scenario=sc, seed=seed, gcs_url="udpout:127.0.0.1:9",
                                      controller="slot" if pilot == "slot" else None,
                                      log_dir=Path(tmp), kill_at=((victim, args.at),))
                    s = fly(spec).summary or {}
                outcome = str(s.get("flight_outcome"))
                outcomes[outcome] += 1
                gaps = [g for g in s.get("out_of_contact", []) if isinstance(g, dict)]
                rows.append({"pilot": pilot, "victim": victim, "seed": seed,
                             "flight_outcome": outcome, "steps": s.get("steps"),
                             "out_of_contact_s": sum(float(g["duration_s"]) for g in gaps)})
                print(json.dumps(rows[-1]), flush=True)
            n = sum(outcomes.values())
            print(f"{pilot:7s} kill sysid {victim}: {outcomes['success']}/{n} success "
                  f"{dict(outcomes)}", flush=True)
    for pilot in args.pilots.split(","):
        mine = [r for r in rows if r["pilot"] == pilot]
        ok = sum(r["flight_outcome"] == "success" for r in mine)
        print(f"{pilot}: {ok}/{len(mine)} = {100 * ok / max(1, len(mine)):.0f} % success")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
