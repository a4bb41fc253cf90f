"""Robustness over an envelope: a grid of scenario variations, pilots side by side.

A grid file (``configs/robustness/<task>.toml``, the user's to edit) names the task, the
episodes and the held-out seed of every point, and the points:

* ``[axes]``: ``"section.field" = [values]``; each value alone is a point, the rest nominal;
* ``[corners] fields = [...]``: every combination of those axes' smallest and largest value;
* ``[[combination]]`` tables: ``name`` and ``set = ["section.field=value", ...]``.

The nominal scenario is always the first point. Every point's scenario is built when the
grid loads, so a bad field or value fails at once, naming it. Each point reports success,
each failure rate and formation error; success and failures carry Wilson 95 % intervals
(descriptive: the verdicts do not come from them). Every pilot flies the same episodes at a
point (the grid's seed), and its success in each is kept. With a reference pilot among them
(``slot``), each other pilot's success is judged against it point by point by a paired
exact test on those episodes, Holm-corrected over the pilot's points, with the smallest
difference each point could have found (:func:`verdicts`).
"""

from __future__ import annotations

import itertools
import math
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from leader_brain.learning.core import FormationCore
from leader_brain.learning.evaluate import ActFn, evaluate
from leader_brain.learning.mcnemar import (
    ALPHA,
    POWER,
    discordant,
    holm,
    mcnemar_exact,
    minimum_detectable_effect,
)
from swarm_sitl.model.config import (
    CONFIG_DIR,
    TASKS,
    ConfigError,
    Scenario,
    load_scenario,
    toml_value,
)
from swarm_sitl.model.outcome import Outcome

Z_95 = 1.959964
RATES = ("success_rate", "collision_rate", "comm_failure_rate", "obstacle_hit_rate",
         "timeout_rate")


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % by default)."""
    if n <= 0:
        raise ValueError(f"need at least one trial, got {n}")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    # At 0 or n successes the bound is exactly 0 or 1; rounding would put it just inside.
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def newcombe_paired(both: int, only_a: int, only_b: int, neither: int) -> tuple[float, float]:
    """95 % interval of rate(b) - rate(a) over paired episodes: Newcombe's (1998) method 10,
    the two Wilson intervals combined with the pairs' correlation phi, whose numerator
    ``both * neither - only_a * only_b`` is taken down by ``n / 2`` when larger (0 between 0
    and ``n / 2``) as his method prescribes."""
    n = both + only_a + only_b + neither
    if n <= 0:
        raise ValueError("need at least one paired episode")
    pa, pb = (both + only_a) / n, (both + only_b) / n
    la, ua = wilson_interval(both + only_a, n)
    lb, ub = wilson_interval(both + only_b, n)
    den = math.sqrt((both + only_a) * (only_b + neither) * (both + only_b) * (only_a + neither))
    cross = both * neither - only_a * only_b
    taken_down = cross - n / 2 if cross > n / 2 else float(min(cross, 0))
    phi = taken_down / den if den > 0 else 0.0
    d = pb - pa
    lo = d - math.sqrt((pb - lb) ** 2 - 2 * phi * (pb - lb) * (ua - pa) + (ua - pa) ** 2)
    hi = d + math.sqrt((ub - pb) ** 2 - 2 * phi * (ub - pb) * (pa - la) + (pa - la) ** 2)
    return lo, hi


def target_verdict(diff: float, lo: float, hi: float, margin: float) -> str:
    """A paired difference ``diff`` (b - a) with its 95 % interval ``[lo, hi]`` judged
    against "b within ``margin`` of a": *shown* when even the interval's lower end is,
    *contradicted* when even its upper end is not, otherwise *consistent* or *cannot tell*
    by the observed difference (any units, the same for all four)."""
    if lo >= -margin:
        return "shown"
    if hi < -margin:
        return "contradicted"
    return "consistent" if diff >= -margin else "cannot tell"


@dataclass(frozen=True)
class GridPoint:
    """One scenario variation: a label and its ``--set`` overrides."""

    label: str
    overrides: tuple[str, ...]


@dataclass(frozen=True)
class RobustnessGrid:
    """A validated grid: every point's scenario loads."""

    task: str
    episodes: int
    seed: int
    points: tuple[GridPoint, ...]

    def scenario(self, point: GridPoint, base: Sequence[str] = ()) -> Scenario:
        """The scenario of one point, on top of ``base`` overrides."""
        return load_scenario(self.task, (*base, *point.overrides))


def default_grid_path(task: str) -> Path:
    """The shipped grid of a task."""
    return CONFIG_DIR / "robustness" / f"{task}.toml"


def _fail(path: Path, message: str) -> ConfigError:
    return ConfigError(f"{path}: {message}")


def _axis_points(path: Path, axes: Any) -> tuple[list[GridPoint], dict[str, list[float]]]:
    if not isinstance(axes, dict):
        raise _fail(path, "[axes] must be a table of \"section.field\" = [values]")
    points, values = [], {}
    for name, vals in axes.items():
        if not isinstance(vals, list) or not vals:
            raise _fail(path, f"axes.{name}: needs a non-empty list of values")
        values[name] = vals
        points += [GridPoint(f"{name}={toml_value(v)}", (f"{name}={toml_value(v)}",))
                   for v in vals]
    return points, values


def _corner_points(path: Path, corners: Any, values: dict[str, list[float]]) -> list[GridPoint]:
    fields = corners.get("fields", []) if isinstance(corners, dict) else None
    if not isinstance(fields, list) or set(corners) - {"fields"}:
        raise _fail(path, "[corners] takes one key, fields = [axis names]")
    unknown = [f for f in fields if f not in values]
    if unknown:
        raise _fail(path, f"corners.fields: {unknown} are not axes")
    if not fields:  # the product of no axes is one empty combination: the nominal again
        return []
    extremes = [(f, (min(values[f]), max(values[f]))) for f in fields]
    out = []
    for combo in itertools.product(*(ends for _, ends in extremes)):
        sets = tuple(f"{f}={toml_value(v)}" for (f, _), v in zip(extremes, combo, strict=True))
        short = " ".join(s.split(".", 1)[1] for s in sets)  # the section is clear from the axes
        out.append(GridPoint(f"corner {short}", sets))
    return out


def _combination_points(path: Path, combos: Any) -> list[GridPoint]:
    if not isinstance(combos, list):
        raise _fail(path, "[[combination]] entries must be tables")
    out = []
    for k, c in enumerate(combos):
        if not (isinstance(c, dict) and set(c) == {"name", "set"} and isinstance(c["set"], list)
                and c["set"] and all(isinstance(x, str) for x in c["set"])):
            raise _fail(path, f"combination {k + 1}: needs name = \"...\" and a non-empty "
                        "set = [\"section.field=value\", ...]")
        out.append(GridPoint(str(c["name"]), tuple(c["set"])))
    return out


def grid_point(task: str, label: str, grid_path: Path | None = None
               ) -> tuple[RobustnessGrid, GridPoint]:
    """The grid (the task's, or ``grid_path``'s) and its point ``label``, as ``swarm eval
    --robustness`` prints it; ConfigError (one line) naming the file when it has none."""
    path = Path(grid_path) if grid_path else default_grid_path(task)
    grid = load_grid(path)
    for point in grid.points:
        if point.label == label:
            return grid, point
    raise ConfigError(f"{path}: no point {label!r}")


def load_grid(path: Path, base: Sequence[str] = ()) -> RobustnessGrid:
    """Read and validate a grid file; ConfigError (one line) on any mistake."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: no such grid file") from exc
    except tomllib.TOMLDecodeError as exc:
        raise _fail(path, f"not valid TOML ({exc})") from exc
    allowed = {"task", "episodes", "seed", "axes", "corners", "combination"}
    if set(data) - allowed:
        raise _fail(path, f"unknown keys {sorted(set(data) - allowed)}; allowed: {sorted(allowed)}")
    task, episodes, seed = data.get("task", "keep"), data.get("episodes", 300), data.get("seed")
    if task not in TASKS:
        raise _fail(path, f"task: must be one of {TASKS}, got {task!r}")
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise _fail(path, f"episodes: must be an integer >= 1, got {episodes!r}")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise _fail(path, f"seed: must be a non-negative integer (held-out seeds), got {seed!r}")
    axes, values = _axis_points(path, data.get("axes", {}))
    points = [GridPoint("nominal", ()), *axes,
              *_corner_points(path, data.get("corners", {}), values),
              *_combination_points(path, data.get("combination", []))]
    grid = RobustnessGrid(task, episodes, seed, tuple(points))
    for point in points:
        try:
            grid.scenario(point, base)
        except ConfigError as exc:
            raise _fail(path, f"point {point.label!r}: {exc}") from exc
    return grid


Pilot = Callable[[Scenario], ActFn]
"""builds a pilot's act function for one point's scenario"""


def run_grid(grid: RobustnessGrid, pilots: dict[str, Pilot], base: Sequence[str] = (),
             progress: Callable[[str], None] | None = None,
             make_core: Callable[[Scenario, int], FormationCore] = FormationCore,
             ) -> list[dict[str, Any]]:
    """Evaluate every pilot at every point on the backend ``make_core`` builds (the
    kinematic core, or ``JsbsimCore``'s FDMs in worker processes); one row per point with
    each pilot's figures and its success in every episode (0/1, episode ``k`` the same for
    every pilot: both backends draw the same episodes and air from the seed)."""
    rows = []
    for point in grid.points:
        sc = grid.scenario(point, base)
        row: dict[str, Any] = {"point": point.label, "overrides": list(point.overrides)}
        for name, make_act in pilots.items():
            res = evaluate(make_act(sc), sc, grid.episodes, grid.seed, make_core=make_core)
            stats = res.stats
            cell = {k: stats[k] for k in (*RATES, "formation_error_mean_m")}
            if "fdm_diverged" in stats:  # where the airframe itself could not fly the point
                cell["fdm_diverged"] = stats["fdm_diverged"]
            # per episode, aligned across pilots: what the paired test of verdicts() needs
            cell["success_per_episode"] = [int(o == Outcome.SUCCESS) for o in res.outcome]
            for k in RATES:
                lo, hi = wilson_interval(round(stats[k] * grid.episodes), grid.episodes)
                cell[k.replace("_rate", "_ci95")] = [lo, hi]
            row[name] = cell
        rows.append(row)
        if progress is not None:
            progress(point.label)
    return rows


REFERENCE_PILOT = "slot"
"""the classical controller every other pilot is judged against when it is in the grid"""
MARKS = {"below": "-", "above": "+", "level": " "}
TEST = ("exact McNemar: two-sided binomial test at p = 1/2 of the discordant episodes "
        "(b: only the pilot succeeds, c: only slot does)")
PAIRING = ("episode k of every point is the k-th episode drawn from the grid's seed, the "
           "same start, target and noise for every pilot")


def verdicts(rows: list[dict[str, Any]], pilots: Sequence[str],
             reference: str = REFERENCE_PILOT,
             alpha: float = ALPHA) -> dict[str, dict[str, Any]]:
    """Per pilot other than ``reference`` (empty when the reference was not flown): the
    paired, corrected test of its success against the reference's at every point.

    At each point the two pilots flew the same episodes, so the test is the exact McNemar
    test on their per-episode successes (:mod:`leader_brain.learning.mcnemar`). The family
    is one pilot's points: Holm–Bonferroni over the pilot's ``len(rows)`` tests against the
    reference, so the chance of any false verdict for that pilot is at most ``alpha``. A
    point is ``below`` (``above``) when its Holm-adjusted p-value is <= ``alpha`` and the
    reference (the pilot) won more of the discordant episodes; ``level`` otherwise.

    Each point also gets ``mde``: the smallest difference in success rate (a fraction) the
    test finds with 80 % power, by exact power (every count of discordant episodes and of
    their split enumerated) at the point's episodes and observed discordance rate, at the
    Bonferroni level ``alpha / len(rows)``. That is the level Holm's first step uses, and
    Holm rejects whatever Bonferroni does, so the figure is what the grid is sure to have
    the power for (Holm's later steps can only find smaller differences). ``None``: no
    difference is findable with so few episodes.
    """
    if reference not in pilots:
        return {}
    m = len(rows)
    out: dict[str, dict[str, Any]] = {}
    for pilot in pilots:
        if pilot == reference:
            continue
        tests = []
        for r in rows:
            mine, theirs = r[pilot]["success_per_episode"], r[reference]["success_per_episode"]
            b, c = discordant(mine, theirs)
            tests.append({"point": r["point"], "episodes": len(mine), "b": b, "c": c,
                          "p": mcnemar_exact(b, c)})
        for t, adjusted in zip(tests, holm([t["p"] for t in tests]), strict=True):
            t["p_holm"] = adjusted
            t["verdict"] = ("level" if adjusted > alpha
                            else "above" if t["b"] > t["c"] else "below")
            t["mde"] = minimum_detectable_effect(t["episodes"], (t["b"] + t["c"]) / t["episodes"],
                                                 alpha / m)
        out[pilot] = {
            "test": TEST, "pairing": PAIRING,
            "family": f"Holm-Bonferroni over the {m} points of {pilot} against {reference}",
            "alpha": alpha, "mde_power": POWER, "mde_alpha": alpha / m,
            "below": [t["point"] for t in tests if t["verdict"] == "below"],
            "above": [t["point"] for t in tests if t["verdict"] == "above"],
            "points": tests,
        }
    return out


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}"


def format_verdicts(judged: dict[str, dict[str, Any]], reference: str = REFERENCE_PILOT
                    ) -> list[str]:
    """Lines per judged pilot: the count below and above, then every point's ``b``, ``c``,
    p-value, Holm-adjusted p-value, minimum detectable effect and verdict."""
    lines = []
    for pilot, v in judged.items():
        tests = v["points"]
        width = max(len(t["point"]) for t in tests)
        lines += [
            f"{pilot} against {reference}: significantly below at {len(v['below'])} of "
            f"{len(tests)} points, above at {len(v['above'])}",
            *(f"  {what}: {label}" for what in ("below", "above") for label in v[what]),
            f"  test: {v['test']}, on the same episodes ({v['pairing']})",
            f"  family: {v['family']}, family-wise alpha {v['alpha']:g}",
            f"  MDE: smallest difference in success rate found with "
            f"{100 * v['mde_power']:.0f} % power at alpha {v['alpha']:g}/{len(tests)} = "
            f"{v['mde_alpha']:.5f} (Bonferroni, Holm's first step), at the point's "
            "observed discordance (exact power)",
            f"  {'point':<{width}} {'b':>4} {'c':>4} {'p':>8} {'p Holm':>8} "
            f"{'MDE pp':>6}  verdict",
        ]
        lines += [f"  {t['point']:<{width}} {t['b']:>4} {t['c']:>4} {t['p']:>8.4f} "
                  f"{t['p_holm']:>8.4f} {_pct(t['mde']):>6}  {t['verdict']}" for t in tests]
    return lines


def format_grid(rows: list[dict[str, Any]], pilots: Sequence[str], episodes: int) -> str:
    """A table: one line per point, per pilot success [95 % CI], failures, formation error;
    against ``slot`` when it was flown, a mark after the interval from the paired,
    Holm-corrected test of :func:`verdicts` (``-`` significantly below, ``+`` above), then
    per pilot its count and every point's test (:func:`format_verdicts`)."""
    judged = verdicts(rows, pilots)
    width = max(len(r["point"]) for r in rows)
    head = f"{'point':<{width}}" + "".join(
        f" | {p[:30]:^44}" for p in pilots)
    sub = " " * width + "".join(f" | {'success [95% CI]':<20} {'coll':>5} {'comm':>5} "
                                f"{'obst':>5} {'t/o':>5} {'form':>5}" for _ in pilots)
    lines = [f"{episodes} episodes per point; rates in %, formation error in m", head, sub]
    for k, r in enumerate(rows):
        line = f"{r['point']:<{width}}"
        for p in pilots:
            c = r[p]
            lo, hi = c["success_ci95"]
            mark = MARKS[judged[p]["points"][k]["verdict"]] if p in judged else " "
            line += (f" | {100 * c['success_rate']:5.1f} [{100 * lo:5.1f},{100 * hi:5.1f}]{mark} "
                     f"{100 * c['collision_rate']:5.1f} {100 * c['comm_failure_rate']:5.1f} "
                     f"{100 * c['obstacle_hit_rate']:5.1f} {100 * c['timeout_rate']:5.1f} "
                     f"{c['formation_error_mean_m']:5.1f}")
            if c.get("fdm_diverged"):  # episodes the airframe itself could not fly
                line += f" ({c['fdm_diverged']} FDM diverged)"
        lines.append(line)
    return "\n".join(lines + format_verdicts(judged))
