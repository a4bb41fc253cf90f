"""The mismatch table: the shipped policy behind ArduPlane and PX4 tuned otherwise.

Lockstep SITL flights of the keep task on JSBSim behind each autopilot personality, one at a
time (``swarm sitl --clock lockstep --autopilot A --backend jsbsim --autopilot-tc-scale X --end-on
comm_failure --seed S``: the env's end on a split swarm), for every autopilot, scale and
seed; prints one JSON line per flight, then the table (success, collisions, mean formation
error, each seed's outcome, the failure reasons) in Markdown:

    nice -n 10 python tools/autopilot_mismatch.py --seeds 10

A flight whose process was lost (a hung leader on a loaded machine) is flown again once and
its outcome says so if it is lost twice.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections import Counter
from pathlib import Path

from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import load_scenario

LOST = ("leader_lost", "vehicle_lost", "radio_lost")
"""outcomes of a lost process rather than of the flight (flown again once)"""


def fly_one(autopilot: str, scale: float, seed: int) -> dict[str, object]:
    """One flight's figures (retried once when a process was lost)."""
    sc = load_scenario("keep")
    s: dict[str, object] = {}
    for _ in range(2):
        with tempfile.TemporaryDirectory() as tmp:
            spec = FlightSpec(scenario=sc, seed=seed, gcs_url="udpout:127.0.0.1:9",
                              log_dir=Path(tmp), backend="jsbsim", autopilot=autopilot,
                              autopilot_tc_scale=scale, leader="fly", end_on="comm_failure",
                              reply_timeout_s=60.0)
            s = fly(spec).summary or {}
        if s.get("outcome") not in LOST:
            break
    return {"autopilot": autopilot, "scale": scale, "seed": seed,
            "outcome": str(s.get("outcome")), "steps": s.get("steps"),
            "collisions": s.get("collisions"),
            "formation_error_mean_m": s.get("formation_error_mean_m")}


def table(rows: list[dict[str, object]]) -> str:
    """The Markdown table of the module doc."""
    out = ["| autopilot | tc scale | success | collisions | formation error (mean) | "
           "per seed | failures |", "|---|---|---|---|---|---|---|"]
    keys = sorted({(str(r["autopilot"]), float(str(r["scale"]))) for r in rows})
    for autopilot, scale in keys:
        mine = [r for r in rows if r["autopilot"] == autopilot and r["scale"] == scale]
        ok = sum(r["outcome"] == "success" for r in mine)
        errors = [float(str(r["formation_error_mean_m"])) for r in mine
                  if r["formation_error_mean_m"] is not None]
        mean = f"{sum(errors) / len(errors):.2f} m" if errors else "-"
        seeds = " ".join("ok" if r["outcome"] == "success" else f"{r['seed']}:{r['outcome']}"
                         for r in mine)
        fails = Counter(str(r["outcome"]) for r in mine if r["outcome"] != "success")
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(fails.items())) or "-"
        collisions = sum(int(str(r["collisions"] or 0)) for r in mine)
        out.append(f"| {autopilot} | {scale:g} | {ok}/{len(mine)} | {collisions} | {mean} | "
                   f"{seeds} | {reasons} |")
    return "\n".join(out)


def main() -> None:
    """Fly the grid, print each flight and the table."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--autopilots", default="arduplane,px4")
    p.add_argument("--scales", default="2,1,0.5", help="comma-separated tc scales, in the "
                   "order flown")
    p.add_argument("--json", type=Path, default=None, help="also write every flight here")
    args = p.parse_args()
    rows = []
    for scale in (float(x) for x in args.scales.split(",")):
        for autopilot in args.autopilots.split(","):
            for seed in range(args.first_seed, args.first_seed + args.seeds):
                rows.append(fly_one(autopilot, scale, seed))
                print(json.dumps(rows[-1]), flush=True)
    print(table(rows))
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
