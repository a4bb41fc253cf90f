"""Every decode path takes any bytes: mutations of valid frames in-process, and a short
coverage-guided atheris run per path from the corpus in ``tests/fuzz_corpus`` (the long
run, 10^6 inputs per path, is ``tools/fuzz.py``; see the README)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
_spec = importlib.util.spec_from_file_location("fuzz_tool", ROOT / "tools" / "fuzz.py")
assert _spec is not None and _spec.loader is not None
fuzz = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fuzz)
CORPUS = ROOT / "tests" / "fuzz_corpus"


def test_the_corpus_has_seeds_for_every_path() -> None:
    seeds = fuzz.seeds()
    assert set(seeds) == set(fuzz.PATHS)
    for path, inputs in seeds.items():  # signing timestamps differ, the frames' sizes not
        assert sorted(len(p.read_bytes()) for p in (CORPUS / path).iterdir()) \
            == sorted(len(d) for d in inputs)


def test_the_seeds_are_accepted_as_valid_input() -> None:
    targets = fuzz.targets()
    for path, inputs in fuzz.seeds().items():
        for data in inputs:
            targets[path](data)


@pytest.mark.parametrize("path", fuzz.PATHS)
def test_mutated_valid_frames_never_raise(path: str) -> None:
    assert fuzz.run_mutations(path, 3000, seed=1) > 0


@pytest.mark.parametrize("path", fuzz.PATHS)
def test_a_short_atheris_run_finds_nothing(path: str, tmp_path: Path) -> None:
    pytest.importorskip("atheris")
    work = tmp_path / "corpus"
    work.mkdir()
    res = subprocess.run([sys.executable, str(ROOT / "tools" / "fuzz.py"), "atheris", path,
                          "--runs", "3000", str(work), str(CORPUS / path)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "Done 3000 runs" in res.stderr
