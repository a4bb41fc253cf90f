"""``tools/paper_table.py`` flies each row's policy as ``swarm eval`` does: a residual policy
on its controller, so its Table 3 row is the policy that was trained, not its correction."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import numpy as np

from leader_brain.commands.eval import policy_act_fn
from leader_brain.learning.evaluate import evaluate
from leader_brain.runtime.policy import load_npz_policy
from swarm_sitl.model.config import load_scenario

ROOT = Path(__file__).resolve().parents[1]
KEEP = ROOT / "leader_brain" / "runtime" / "policies" / "keep"


def _tool() -> ModuleType:
    spec = importlib.util.spec_from_file_location("paper_table", ROOT / "tools" / "paper_table.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_residual_row_flies_on_its_controller_as_swarm_eval_does() -> None:
    tool = _tool()
    policy = load_npz_policy(KEEP)
    assert policy.meta.get("residual") == "slot"  # the shipped keep policy is a residual
    sc = load_scenario("keep")
    row = tool.eval_pilot(policy, sc, 8, 20000)
    ref = evaluate(policy_act_fn("default", sc)[0], sc, 8, 20000)
    assert row["outcome"] == ref.outcome.tolist()
    np.testing.assert_array_equal(row["returns"], ref.returns)
    assert row["success_rate"] == ref.stats["success_rate"] > 0.5


def test_a_residual_rows_decision_time_includes_its_controller() -> None:
    t = _tool().timing(load_npz_policy(KEEP), load_scenario("keep"), 1, 20000)
    assert t["steps_timed"] > 50
    assert t["all_decisions_ms"] > t["inference_ms"] > 0
