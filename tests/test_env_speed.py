"""The env's fast paths give the bits of the slow ones: the view kept through an autoreset,
and swarm bench env's ceiling, radio and scaling figures come from one run."""

from __future__ import annotations

import argparse

import numpy as np

import pytest

import leader_brain.bench.env as bench_env
from leader_brain.bench.env import format_bench_env, ideal_radio, run_bench_env
from leader_brain.learning.core import FormationCore
from swarm_sitl.model.config import load_scenario

RADIO = ("comm.loss_prob=0.1", "comm.latency_s=0.1", "comm.jitter_s=0.02")


def test_view_after_a_partial_reset_equals_a_full_recomputation() -> None:
    core = FormationCore(load_scenario("keep", RADIO), 16)
    core.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(12):
        core.view()
        core.step(rng.uniform(-1, 1, (16, 6, 2)) * core.params.action_max)
    core.view()  # cached, as the vector env's final observations leave it
    mask = np.zeros(16, dtype=bool)
    mask[[1, 5, 11]] = True
    core.reset(mask=mask)
    kept = core.view()
    core._view = None
    fresh = core.view()
    for a, b in zip(kept, fresh, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.any(kept.age_s[~mask] > 0)  # the kept rows are old views, not all fresh


def test_ideal_radio_drops_loss_and_delay_only() -> None:
    sc = load_scenario("keep", RADIO)
    ideal = ideal_radio(sc)
    assert not ideal.comm.radio.lossy and not ideal.comm.radio.delayed
    assert ideal.comm.d_com_m == sc.comm.d_com_m and ideal.model == sc.model


def test_bench_env_reports_ceiling_radio_and_scaling() -> None:
    args = argparse.Namespace(num_envs=4, steps=3, peer_steps=1, task="keep", scaling=False)
    r = run_bench_env(args, load_scenario("keep", RADIO))
    assert 0 < r["ceiling_ratio"] < 1 and 0 < r["radio_ratio"]
    text = format_bench_env(r)
    assert "dynamics-only ceiling" in text and "this radio / ideal radio" in text
    plain = run_bench_env(args, load_scenario("keep"))
    assert "radio_ratio" not in plain


def test_bench_env_scaling_prints_ours_and_the_ceiling_per_env_count(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(bench_env, "SCALING_ENVS", (1, 4))
    monkeypatch.setattr(bench_env, "SCALING_STEPS", (2, 2))
    args = argparse.Namespace(num_envs=4, steps=2, peer_steps=1, task="keep", scaling=True)
    r = run_bench_env(args, load_scenario("keep"))
    assert list(r["scaling"]) == ["1", "4"]
    for point in r["scaling"].values():
        ours, top = point["env_steps_per_s"], point["ceiling_env_steps_per_s"]
        assert 0 < ours and 0 < top and point["ceiling_ratio"] == pytest.approx(ours / top)
    lines = format_bench_env(r).splitlines()
    assert any("ceiling" in line and "share" in line for line in lines)
    assert sum(line.split()[0] in ("1", "4") and line.endswith("%") for line in lines) == 2
