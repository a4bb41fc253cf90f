"""``swarm demo``: flies, shows the live view, reports where everything is, within a minute."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from leader_brain.cli import main


@pytest.mark.slow
def test_demo_finishes_within_a_minute_and_says_where_things_are(tmp_path, monkeypatch,
                                                                  capsys) -> None:
    monkeypatch.chdir(tmp_path)
    start = time.monotonic()
    assert main(["demo"]) == 0
    assert time.monotonic() - start < 60
    out = capsys.readouterr().out
    assert "swarm monitor" in out and "follower" in out  # the live view was drawn
    assert '"outcome": "success"' in out
    for label in ("summary:", "tlog:", "track plot:"):
        path = re.search(rf"^{label}\s+(\S+)", out, re.M).group(1)
        assert (tmp_path / Path(path)).stat().st_size > 0
    assert "QGroundControl" in out and "mavproxy.py --master=udpin:127.0.0.1:14550" in out
