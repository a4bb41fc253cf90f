"""Key and replay-state files: anything but a small private regular file is refused before
it is read, with one line; writes never race, never follow a planted symlink."""

from __future__ import annotations

import json
import multiprocessing
import os
import subprocess
import sys
from pathlib import Path

import pytest

from follower_firmware.keys import (
    KeyFileError,
    load_or_create_key,
    load_replay,
    read_key,
    replay_path,
    save_replay,
)


def _swarm(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "leader_brain.cli", *args],
                          capture_output=True, text=True, timeout=timeout_s)


def _one_line(res: subprocess.CompletedProcess[str], needle: str) -> None:
    assert res.returncode == 2, res.stdout + res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], res.stderr


def test_a_dangling_symlink_is_refused_not_replaced(tmp_path: Path) -> None:
    path = tmp_path / "swarm.key"
    path.symlink_to(tmp_path / "gone")
    with pytest.raises(KeyFileError, match="a symlink that points nowhere"):
        load_or_create_key(path)
    assert path.is_symlink() and not (tmp_path / "gone").exists()
    _one_line(_swarm("key", "show-id", "--key-file", str(path)), "points nowhere")


def test_a_looping_symlink_is_refused(tmp_path: Path) -> None:
    a, b = tmp_path / "a.key", tmp_path / "b.key"
    a.symlink_to(b)
    b.symlink_to(a)
    with pytest.raises(KeyFileError, match="symbolic links"):
        load_or_create_key(a)
    assert a.is_symlink() and b.is_symlink()


def test_a_fifo_is_refused_at_once(tmp_path: Path) -> None:
    path = tmp_path / "swarm.key"
    os.mkfifo(path, 0o600)
    # a writer never comes: reading it would hang forever
    _one_line(_swarm("key", "show-id", "--key-file", str(path), timeout_s=30),
              "is not a regular file (a FIFO)")
    with pytest.raises(KeyFileError, match="a FIFO"):
        load_replay(path)


def test_dev_zero_and_a_huge_file_are_refused_unread(tmp_path: Path) -> None:
    _one_line(_swarm("key", "show-id", "--key-file", "/dev/zero", timeout_s=30),
              "/dev/zero is not a regular file (a character device)")
    big = tmp_path / "swarm.key"
    with open(big, "wb") as f:
        f.truncate(1 << 30)  # sparse: 1 GiB that costs nothing to make
    big.chmod(0o600)
    with pytest.raises(KeyFileError, match="more than 4096"):
        read_key(big)


def test_an_unwritable_key_folder_is_one_line(tmp_path: Path) -> None:
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("")
    path = blocker / "swarm.key"  # its folder is a file: no user can write there
    _one_line(_swarm("key", "new", "--key-file", str(path)), f"cannot write {path}")
    _one_line(_swarm("sitl", "--key-file", str(path), "--log-dir", str(tmp_path / "run")),
              f"cannot write {path}")


def test_key_new_never_overwrites_even_when_racing(tmp_path: Path) -> None:
    path = tmp_path / "swarm.key"
    res = [subprocess.Popen([sys.executable, "-m", "leader_brain.cli", "key", "new",
                             "--key-file", str(path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True) for _ in range(5)]
    outs = [p.communicate(timeout=60) for p in res]
    made = [out for out, _ in outs if out.startswith("new key")]
    assert len(made) == 1, outs  # exactly one created it; the others were refused
    assert made[0].split()[2] in subprocess.run(
        [sys.executable, "-m", "leader_brain.cli", "key", "show-id", "--key-file", str(path)],
        capture_output=True, text=True, timeout=60, check=True).stdout
    # no temp file left anywhere, and the whole set issued once
    assert sorted(p.name for p in tmp_path.iterdir()) == ["swarm.key", "swarm.key.links"]
    assert sorted(p.name for p in (tmp_path / "swarm.key.links").iterdir()) == [
        f"uav{n}.key" for n in range(1, 7)]


def _writer(key_path: str, n: int) -> bytes:
    """One of five runs at once: take the key, then save replay state again and again."""
    key = load_or_create_key(Path(key_path))
    for k in range(n):
        save_replay(replay_path(Path(key_path), "vehicle3"), k, {(0, 1, 191): k})
    return key


def test_five_runs_at_once_neither_race_nor_fail(tmp_path: Path) -> None:
    path = tmp_path / "swarm.key"
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(5) as pool:
        keys = pool.starmap(_writer, [(str(path), 200)] * 5)
    assert len(set(keys)) == 1 and read_key(path) == keys[0]  # one key for all five
    state = replay_path(path, "vehicle3")
    assert json.loads(state.read_text())["sent"] == 199
    assert state.stat().st_mode & 0o777 == 0o600
    assert [p.name for p in state.parent.iterdir()] == ["vehicle3.json"]  # no temp left
