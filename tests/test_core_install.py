"""The core install (``pip install .``, no extras) flies the SITL and the leader's ``swarm
fly`` and pulls no torch, gymnasium or onnxruntime."""

from __future__ import annotations

import json
import shutil
import subprocess
import venv
from pathlib import Path

import pytest
from fake_peers import Peer, swarm

from follower_firmware.keys import link_key_path, read_key
from leader_brain.learning.onnx_export import export_onnx
from leader_brain.runtime.policy import load_npz_policy, shipped_policy_dir
from swarm_sitl.processes.launcher import free_udp_ports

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
                                 "matplotlib", "onnx", "onnxruntime"}), sorted(installed)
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

    _fly_from_the_core_install(env_dir / "bin" / "swarm", tmp_path)


def _fly_from_the_core_install(swarm_bin: Path, tmp_path: Path) -> None:
    """swarm fly --help, a dry run with the npz policy, and a one-line hint for an .onnx."""
    def run(*argv: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([swarm_bin, *argv], cwd=tmp_path, capture_output=True, text=True,
                              timeout=120)

    assert run("fly", "--help").returncode == 0
    key_file, plan = tmp_path / "fly.key", tmp_path / "plan.json"
    assert run("key", "new", "--key-file", str(key_file)).returncode == 0
    assert run("fly", "--write-plan", str(plan)).returncode == 0
    port = free_udp_ports(1)[0]
    base = ("fly", "--plan", str(plan), "--link", f"udpin:127.0.0.1:{port}", "--key-file",
            str(key_file), "--listen-s", "0.5")
    # swarm key new issues the set: each UAV signs with the link key it shares with the leader
    with swarm([Peer(i, read_key(link_key_path(key_file, i))) for i in range(1, 7)], port):
        proc = run(*base, "--policy", "default", "--dry-run", "--decisions", "1")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert sum(line.startswith("dry-run") for line in proc.stdout.splitlines()) == 6
    onnx_file = export_onnx(load_npz_policy(shipped_policy_dir("keep")), tmp_path / "keep.onnx")
    proc = run(*base, "--policy", str(onnx_file))
    assert proc.returncode == 2 and "[deploy] extra" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
