"""The ``slow`` marker (tests/conftest.py): a local run skips the slow tests and says how
many it skipped; CI (``CI=true``), ``SWARM_SLOW=1`` and ``--runslow`` run them."""

from __future__ import annotations

from pathlib import Path

import pytest

CONFTEST = Path(__file__).with_name("conftest.py")
TESTS = """
import pytest

@pytest.mark.slow
def test_slow():
    pass

def test_fast():
    pass
"""


@pytest.fixture
def suite(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> pytest.Pytester:
    """A two-test suite (one slow) under this repository's conftest, outside CI."""
    monkeypatch.delenv("CI", raising=False)  # CI itself runs this test with CI=true
    monkeypatch.delenv("SWARM_SLOW", raising=False)
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")  # scanning the venv costs seconds
    pytester.makeconftest(CONFTEST.read_text())
    pytester.makeini("[pytest]\nmarkers =\n    slow: long-running\n")
    pytester.makepyfile(TESTS)
    return pytester


def test_a_local_run_skips_the_slow_tests_and_says_so(suite: pytest.Pytester) -> None:
    res = suite.runpytest("-rs")
    res.assert_outcomes(passed=1, skipped=1)
    res.stdout.fnmatch_lines(["1 slow test(s) skipped: CI runs them*",
                              "*slow: runs in CI; locally with --runslow or SWARM_SLOW=1*"])


@pytest.mark.parametrize(("env", "args"), [({"CI": "true"}, []), ({"SWARM_SLOW": "1"}, []),
                                           ({}, ["--runslow"])],
                         ids=["CI=true", "SWARM_SLOW=1", "--runslow"])
def test_ci_and_the_opt_ins_run_the_slow_tests(suite: pytest.Pytester,
                                                monkeypatch: pytest.MonkeyPatch,
                                                env: dict[str, str], args: list[str]) -> None:
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    res = suite.runpytest(*args)
    res.assert_outcomes(passed=2)
    assert "slow test(s) skipped" not in res.stdout.str()


def test_ci_false_is_a_local_run(suite: pytest.Pytester, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CI", "false")
    suite.runpytest().assert_outcomes(passed=1, skipped=1)


def test_a_deselected_slow_test_is_not_counted_as_skipped(suite: pytest.Pytester) -> None:
    res = suite.runpytest("-k", "fast")
    res.assert_outcomes(passed=1)
    assert "slow test(s) skipped" not in res.stdout.str()
