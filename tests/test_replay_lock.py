"""One role on one key set at a time: two runs sharing a key set would refuse each other's
frames as replays, so the second is refused at its start, in one line, and the lock goes
with the first process however it ends."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from follower_firmware.keys import KeyFileError, load_or_create_set, signing_for
from follower_firmware.link import AIR_LINK

_HOLDER = """
import sys, time
from pathlib import Path
from follower_firmware.keys import signing_for
from follower_firmware.link import AIR_LINK
signing = signing_for(Path(sys.argv[1]), sys.argv[2], AIR_LINK)
print("held", flush=True)
time.sleep(60)
"""


def _hold(key_path: Path, role: str) -> subprocess.Popen[str]:
    child = subprocess.Popen([sys.executable, "-c", _HOLDER, str(key_path), role],
                             stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None
    assert child.stdout.readline().strip() == "held", "the holder process did not start"
    return child


@pytest.mark.parametrize("role", ["vehicle3", "leader"])
def test_a_second_process_on_a_role_in_use_is_refused_until_the_first_ends(
        tmp_path: Path, role: str) -> None:
    key_path = tmp_path / "swarm.key"
    load_or_create_set(key_path)
    holder = _hold(key_path, role)
    try:
        with pytest.raises(KeyFileError, match="in use by another running process.*--key-file"):
            signing_for(key_path, role, AIR_LINK)
        signing_for(key_path, "vehicle4" if role != "vehicle4" else "vehicle5", AIR_LINK)
    finally:
        holder.kill()
        holder.wait(timeout=10)
    assert signing_for(key_path, role, AIR_LINK) is not None


def test_one_process_may_claim_its_own_role_again(tmp_path: Path) -> None:
    key_path = tmp_path / "swarm.key"
    load_or_create_set(key_path)
    first = signing_for(key_path, "vehicle2", AIR_LINK)
    second = signing_for(key_path, "vehicle2", AIR_LINK)
    assert first is not second
