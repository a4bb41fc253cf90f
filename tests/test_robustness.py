"""The robustness grid: its file is validated with one-line errors, the intervals are the
Wilson ones, ``swarm eval --robustness`` puts pilots side by side, and a pilot is judged
against slot by the exact paired test on the same episodes, Holm-corrected over its points."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from leader_brain.cli import main
from leader_brain.learning.mcnemar import (
    binom_cdf_half,
    critical_count,
    holm,
    mcnemar_exact,
    mcnemar_power,
    minimum_detectable_effect,
)
from leader_brain.learning.robustness import (
    MARKS,
    default_grid_path,
    format_grid,
    load_grid,
    newcombe_paired,
    target_verdict,
    verdicts,
    wilson_interval,
)
from swarm_sitl.model.config import TASKS, ConfigError

GOOD = '''task = "keep"
episodes = 20
seed = 777001
[axes]
"noise.wind_x_mps" = [-2.0, 2.0]
"comm.d_com_m" = [28.0, 32.0]
[corners]
fields = ["noise.wind_x_mps", "comm.d_com_m"]
[[combination]]
name = "both"
set = ["noise.wind_x_mps=1.0", "comm.loss_prob=0.05"]
'''


def test_wilson_interval_against_published_values() -> None:
    # Newcombe (1998), Statistics in Medicine 17:857, Table I: 81/263 -> 0.2553 to 0.3662.
    lo, hi = wilson_interval(81, 263)
    assert (round(lo, 4), round(hi, 4)) == (0.2553, 0.3662)
    assert wilson_interval(0, 100)[0] == 0.0 and wilson_interval(100, 100)[1] == 1.0
    assert wilson_interval(100, 100)[0] == pytest.approx(0.963, abs=5e-4)


def test_newcombe_paired_interval_on_a_worked_example_and_its_edges() -> None:
    # Altman et al. (2000), Statistics with Confidence, Table 6.2: 14 both, 5 only the first,
    # 0 only the second, 22 neither; method 10 as biostatUZH's confIntPairedProportion
    # computes it (phi's numerator 14 * 22 taken down by n / 2): 0.0115 to 0.2265.
    lo, hi = newcombe_paired(14, 0, 5, 22)
    assert (round(lo, 4), round(hi, 4)) == (0.0115, 0.2265)
    assert newcombe_paired(14, 5, 0, 22) == pytest.approx((-hi, -lo))
    # Every episode concordant: either way by the Wilson margin of the shared rate.
    margin = 1.0 - wilson_interval(80, 80)[0]
    assert newcombe_paired(80, 0, 0, 0) == pytest.approx((-margin, margin))
    with pytest.raises(ValueError):
        newcombe_paired(0, 0, 0, 0)


@pytest.mark.parametrize(("diff", "lo", "hi", "expected"), [
    (-0.3, -4.4, 3.7, "shown"), (-0.7, -5.1, 3.7, "consistent"),
    (-6.3, -10.9, -1.8, "cannot tell"), (-10.3, -15.2, -5.5, "contradicted")])
def test_target_verdict_reads_the_interval_against_the_margin(diff, lo, hi, expected) -> None:
    assert target_verdict(diff, lo, hi, 5.0) == expected


def test_grid_points_nominal_axes_corners_and_combinations(tmp_path) -> None:
    path = tmp_path / "g.toml"
    path.write_text(GOOD)
    grid = load_grid(path)
    labels = [p.label for p in grid.points]
    assert labels[0] == "nominal" and len(labels) == 1 + 4 + 4 + 1
    assert "corner wind_x_mps=-2.0 d_com_m=32.0" in labels
    assert grid.points[-1].overrides == ("noise.wind_x_mps=1.0", "comm.loss_prob=0.05")
    path.write_text(GOOD.replace('fields = ["noise.wind_x_mps", "comm.d_com_m"]', "fields = []"))
    assert [p.label for p in load_grid(path).points] == [labels[0], *labels[1:5], labels[-1]]


@pytest.mark.parametrize(("change", "named"), [
    (("[axes]", "[axes]\n\"noise.bogus\" = [1.0]"), "noise.bogus"),
    (("\"comm.d_com_m\" = [28.0, 32.0]", "\"comm.d_com_m\" = []"), "axes.comm.d_com_m"),
    (("\"comm.d_com_m\" = [28.0, 32.0]", "\"comm.d_com_m\" = [2.0]"), "comm.d_com_m"),
    (("episodes = 20", "episodes = 0"), "episodes"),
    (("seed = 777001", "seed = 777001\nmystery = 1"), "mystery"),
    (("[axes]", "[axes]\n\"comm.latency_s\" = [1.5]"), "comm.latency_s"),
    (("fields = [\"noise.wind_x_mps\", \"comm.d_com_m\"]", "fields = [\"noise.sigma_xy_mps\"]"),
     "corners.fields"),
])
def test_a_bad_grid_is_refused_naming_what(tmp_path, change, named) -> None:
    path = tmp_path / "g.toml"
    path.write_text(GOOD.replace(*change))
    with pytest.raises(ConfigError) as err:
        load_grid(path)
    assert named in str(err.value) and "\n" not in str(err.value)


def test_shipped_grids_load() -> None:
    for task in TASKS:
        if default_grid_path(task).exists():
            assert load_grid(default_grid_path(task)).task == task
    assert default_grid_path("keep").exists()


def test_eval_robustness_json_pilots_side_by_side(tmp_path, capsys) -> None:
    path = tmp_path / "g.toml"
    path.write_text(GOOD)
    assert main(["eval", "--robustness", str(path), "--pilot", "slot", "--pilot", "none",
                 "--episodes", "10", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pilots"] == ["slot", "none"] and len(out["points"]) == 10
    nominal = out["points"][0]
    assert nominal["slot"]["success_rate"] > nominal["none"]["success_rate"]
    lo, hi = nominal["slot"]["success_ci95"]
    assert lo <= nominal["slot"]["success_rate"] <= hi
    # every episode's success is kept, aligned: the paired test's counts come from them
    for pilot in ("slot", "none"):
        success = nominal[pilot]["success_per_episode"]
        assert len(success) == 10 and sum(success) / 10 == nominal[pilot]["success_rate"]
    test = out["against_slot"]["none"]["points"][0]
    assert (test["b"], test["c"]) == (
        sum(n and not s for n, s in zip(nominal["none"]["success_per_episode"],
                                        nominal["slot"]["success_per_episode"], strict=True)),
        sum(s and not n for n, s in zip(nominal["none"]["success_per_episode"],
                                        nominal["slot"]["success_per_episode"], strict=True)))
    assert "10 points" in out["against_slot"]["none"]["family"]
    # no control breaks up: significantly below slot wherever slot flies
    assert nominal["point"] in out["against_slot"]["none"]["below"]
    assert out["against_slot"]["none"]["above"] == []


RATES0 = {"collision_rate": 0.0, "comm_failure_rate": 0.0, "obstacle_hit_rate": 0.0,
          "timeout_rate": 0.0, "formation_error_mean_m": 1.0}


def _cell(success: list[int]) -> dict:
    n = len(success)
    return {**RATES0, "success_rate": sum(success) / n,
            "success_ci95": list(wilson_interval(sum(success), n)),
            "success_per_episode": success}


def _pair(n: int, both: int, only_pilot: int, only_slot: int) -> tuple[list[int], list[int]]:
    """Aligned success vectors: ``both`` episodes won by both, then the discordant ones."""
    rest = n - both - only_pilot - only_slot
    pilot = [1] * both + [1] * only_pilot + [0] * only_slot + [0] * rest
    slot = [1] * both + [0] * only_pilot + [1] * only_slot + [0] * rest
    return pilot, slot


def _rows(pairs: list[tuple[list[int], list[int]]]) -> list[dict]:
    return [{"point": f"p{k}", "x": _cell(x), "slot": _cell(s)}
            for k, (x, s) in enumerate(pairs)]


def test_binomial_tail_and_mcnemar_against_hand_sums() -> None:
    # P(X <= k), X ~ Bin(n, 1/2): sums of binomial coefficients over 2**n
    assert binom_cdf_half(0, 3) == 1 / 8 and binom_cdf_half(1, 4) == 5 / 16
    assert binom_cdf_half(2, 10) == (1 + 10 + 45) / 1024
    assert binom_cdf_half(5, 5) == 1.0 and binom_cdf_half(-1, 5) == 0.0
    assert mcnemar_exact(0, 3) == mcnemar_exact(3, 0) == 0.25
    assert mcnemar_exact(1, 9) == 2 * 11 / 1024
    assert mcnemar_exact(2, 12) == pytest.approx(2 * (1 + 14 + 91) / 2**14, rel=1e-15)
    assert mcnemar_exact(0, 11) == 2 / 2048 and mcnemar_exact(4, 4) == 1.0
    assert mcnemar_exact(0, 0) == 1.0
    # large counts stay exact: 2 P(X <= 100), X ~ Bin(300, 1/2), by Python's big integers
    exact = 2 * sum(math.comb(300, i) for i in range(101)) / 2**300
    assert mcnemar_exact(100, 200) == pytest.approx(exact, rel=1e-12) and 0 < exact < 1e-8
    assert critical_count(11, 0.05 / 39) == 11 and critical_count(10, 0.05 / 39) == 11


def test_holm_step_down() -> None:
    # sorted 0.01, 0.02, 0.03, 0.04 over m = 4: x4, x3, x2, x1 = 0.04, 0.06, 0.06, 0.04,
    # the last raised to 0.06 (non-decreasing), all back in the given order
    assert holm([0.04, 0.01, 0.03, 0.02]) == pytest.approx([0.06, 0.04, 0.06, 0.06])
    assert holm([0.001, 0.2, 0.6]) == pytest.approx([0.003, 0.4, 0.6])
    # capped at 1; a later, larger p cannot come out smaller than an earlier adjusted one
    assert holm([0.5, 0.9]) == [1.0, 1.0]
    assert holm([0.011, 0.012]) == pytest.approx([0.022, 0.022])
    # step-down: Holm rejects at 0.05 what Bonferroni (0.05 / 3 each) does not
    adjusted = holm([0.01, 0.02, 0.04])
    assert [a <= 0.05 for a in adjusted] == [True, True, True]
    assert [3 * p <= 0.05 for p in (0.01, 0.02, 0.04)] == [True, False, False]


@pytest.mark.parametrize(("pair", "expected"), [
    # 3/300 against 0/300, on different episodes: p = 0.25, level (the old test said above)
    (_pair(300, 0, 3, 0), "level"),
    # 11 discordant all slot's way: p = 2 / 2048, under 0.05 / 39 even as Holm's first step
    (_pair(300, 280, 0, 11), "below"),
    (_pair(300, 280, 11, 0), "above"),
    # 10 all one way: p = 2 / 1024, over 0.05 / 39
    (_pair(300, 280, 0, 10), "level"),
])
def test_a_pilot_is_judged_against_slot_by_the_paired_corrected_test(pair, expected) -> None:
    level = _pair(300, 290, 0, 0)
    rows = _rows([pair] + [level] * 38)
    v = verdicts(rows, ["x", "slot"])["x"]
    assert v["points"][0]["verdict"] == expected
    assert v["below"] == (["p0"] if expected == "below" else [])
    assert v["above"] == (["p0"] if expected == "above" else [])
    assert "39 points" in v["family"]
    text = format_grid(rows, ["x", "slot"], 300)
    assert f"below at {int(expected == 'below')} of 39 points" in text
    assert f"above at {int(expected == 'above')}" in text
    assert text.splitlines()[3].split("|")[1].split("]")[1][0] == MARKS[expected]


def test_the_paired_test_sees_what_the_intervals_did_not() -> None:
    # 150/300 against 165/300, slot winning every one of the 15 discordant episodes: the
    # pilot's interval holds slot's 55 % (the old rule said level), the paired test does not
    pilot, slot = _pair(300, 150, 0, 15)
    _, hi = wilson_interval(sum(pilot), 300)
    assert hi > sum(slot) / 300
    v = verdicts(_rows([(pilot, slot)] * 39), ["x", "slot"])["x"]
    assert v["points"][0]["p"] == 2 / 2**15
    assert len(v["below"]) == 39


def test_the_family_is_the_pilots_points() -> None:
    # p = 0.0215 alone is below at 0.05; among 39 points Holm needs p <= 0.05 / 39
    pair = _pair(300, 280, 1, 11)
    assert verdicts(_rows([pair]), ["x", "slot"])["x"]["below"] == ["p0"]
    assert verdicts(_rows([pair] + [_pair(300, 300, 0, 0)] * 38), ["x", "slot"])["x"][
        "below"] == []
    with pytest.raises(ValueError, match="same episodes"):
        verdicts(_rows([(pair[0], pair[1][:-1])]), ["x", "slot"])
    assert verdicts(_rows([pair]), ["x"]) == {}


def test_minimum_detectable_effect() -> None:
    alpha = 0.05 / 39
    # three sizes show the trend; n = 3000 took 10 s (the power sums an n x n table per step)
    mdes = [minimum_detectable_effect(n, 0.05, alpha) for n in (100, 300, 1000)]
    assert all(a > b for a, b in zip(mdes, mdes[1:], strict=False))
    # more disagreement between the pilots, more noise: a larger effect to find
    assert (minimum_detectable_effect(300, 0.0, alpha) < minimum_detectable_effect(300, 0.1, alpha)
            < minimum_detectable_effect(300, 0.3, alpha))
    # with no discordance an effect delta needs D >= 11 discordant episodes, D ~ Bin(300, delta):
    # the MDE is where P(D >= 11) reaches 0.8
    delta = minimum_detectable_effect(300, 0.0, alpha)
    assert delta is not None

    def at_least_11(q: float) -> float:
        return 1 - sum(math.comb(300, k) * q**k * (1 - q) ** (300 - k) for k in range(11))

    assert at_least_11(delta) >= 0.8 > at_least_11(delta - 2e-4)
    assert mcnemar_power(300, 0.1, 0.05, 0.05) == pytest.approx(0.7445, abs=1e-3)  # 20k MC draws
    # 10 episodes cannot reach p <= 0.05 / 39 however they fall
    assert minimum_detectable_effect(10, 0.0, alpha) is None


def test_eval_robustness_bad_grid_is_one_line_exit_2(tmp_path) -> None:
    path = tmp_path / "g.toml"
    path.write_text(GOOD.replace("[axes]", "[axes]\n\"noise.bogus\" = [1.0]"))
    proc = subprocess.run([sys.executable, "-m", "leader_brain.cli", "eval", "--robustness",
                           str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
