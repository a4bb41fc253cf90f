"""The core install (``pip install .``, no extras) flies the SITL and pulls no torch."""

from __future__ import annotations

import json
import shutil
import subprocess
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_core_install_flies_sitl_without_torch(tmp_path: Path) -> None:
    # Build from a copy: a regular install writes build/ into the source tree.
    src = tmp_path / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".venv", ".git", "runs", "build", "*.egg-info", "__pycache__", ".*_cache"))
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    py = env_dir / "bin" / "python"
    subprocess.run([py, "-m", "pip", "install", "-q", "-c", str(ROOT / "constraints.txt"),
                    str(src)], check=True, timeout=900)
    listed = subprocess.run([py, "-m", "pip", "list", "--format=json"], check=True,
                            capture_output=True, text=True).stdout
    installed = {p["name"].lower() for p in json.loads(listed)}
    assert {"numpy", "pymavlink", "jsbsim", "swarm-sitl"} <= installed
    assert installed.isdisjoint({"torch", "gymnasium", "stable-baselines3", "tensorboard",
                                 "matplotlib"}), sorted(installed)
    run = tmp_path / "run"
    proc = subprocess.run([env_dir / "bin" / "swarm", "sitl", "--gcs", "udpout:127.0.0.1:9",
                           "--log-dir", str(run)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert json.loads((run / "summary.json").read_text())["outcome"] == "success"
    # A command that needs an extra says which one, in one line.
    proc = subprocess.run([env_dir / "bin" / "swarm", "train", "--steps", "64", "--out",
                           str(tmp_path / "r")], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2 and "[train]" in proc.stderr
