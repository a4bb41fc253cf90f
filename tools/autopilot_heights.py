"""Height traces of the adapters' old and new rules behind the personalities on JSBSim.

``python tools/autopilot_heights.py [OUT.png]`` flies, in-process
(``swarm_sitl.autopilots.trial``), 60 s of level flight, 20 s at 35 deg right, 20 s at
35 deg left and level again through each adapter (ArduPlane, PX4) with the rules it used to
send and the ones it sends now, prints each trace's worst height error and, with
matplotlib (the ``[train]`` extra), plots the four height traces to ``OUT.png`` (default
``docs/autopilot-heights.png``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from follower_firmware.params import FirmwareParams
from swarm_sitl.autopilots.trial import Trace, bank_command, fly_trial

TURNS = [(0.0, 0.0), (5.0, 35.0), (25.0, -35.0), (45.0, 0.0)]
RULES = {"old": {"arduplane": "type_mask 7 (pitch 0 and throttle forced)",
                 "px4": "yaw rate g tan(phi)/v, pitch rate 0"},
         "new": {"arduplane": "type_mask 198 (roll only, TECS flies)",
                 "px4": "q = g sin tan / v, r = g sin / v, height loop"}}


def main(argv: list[str]) -> int:
    """Fly the four trials, print the figures, plot them if matplotlib is there."""
    out = Path(argv[0]) if argv else Path("docs/autopilot-heights.png")
    command = bank_command(TURNS, FirmwareParams())
    traces: dict[tuple[str, str], Trace] = {}
    for autopilot in ("arduplane", "px4"):
        for rules in ("old", "new"):
            trace = fly_trial(autopilot, rules, command, 60.0)
            traces[autopilot, rules] = trace
            end = f"FDM gave up at {trace.t_s[-1]:.1f} s ({trace.diverged})" \
                if trace.diverged else f"worst error {trace.worst_error_m:.1f} m, " \
                f"end {trace.height_m[-1]:+.1f} m"
            print(f"{autopilot:9s} {rules}: {RULES[rules][autopilot]}: {end}")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ModuleNotFoundError:
        print("matplotlib is not installed (the [train] extra): no plot")
        return 0
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, autopilot in zip(axes, ("arduplane", "px4"), strict=True):
        for rules, style in (("old", "r-"), ("new", "b-")):
            t = traces[autopilot, rules]
            ax.plot(t.t_s, t.height_m, style, label=f"{rules}: {RULES[rules][autopilot]}")
        for start_s, _ in TURNS[1:]:
            ax.axvline(start_s, color="0.8", lw=0.8)
        ax.set_title(f"{autopilot} personality on JSBSim (x8), ±35 deg turns")
        ax.set_xlabel("time (s)")
        ax.legend(fontsize=7, loc="lower left")
    axes[0].set_ylabel("height above start (m)")
    axes[0].set_ylim(-62, 5)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"plot: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
