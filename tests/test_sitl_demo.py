"""``swarm demo``: flies, shows the live view, reports where everything is, within a minute."""

from __future__ import annotations

import re
import time
from pathlib import Path

import numpy as np
import pytest

from leader_brain.cli import main
from leader_brain.runtime.policy import shipped_policy_dir
from leader_brain.sitl.flight import pilot_name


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
    assert "pilot: shipped keep policy" in out  # by name, not by its path on this machine
    for label in ("summary:", "tlog:", "track plot:"):
        path = re.search(rf"^{label}\s+(\S+)", out, re.M).group(1)
        assert (tmp_path / Path(path)).stat().st_size > 0
    assert "QGroundControl" in out and "mavproxy.py --master=udpin:127.0.0.1:14550" in out


def test_the_pilot_is_named_as_given_and_a_long_plot_title_fits_its_figure(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert pilot_name(str(shipped_policy_dir("keep")), None) == "shipped keep policy"
    assert pilot_name(None, "slot") == "controller slot"
    assert pilot_name("runs/x/policy", None) == "policy runs/x/policy"
    plots = pytest.importorskip("leader_brain.learning.plots")
    figures = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figures.append(fig) or path)
    tracks = np.cumsum(np.ones((20, 1, 6, 2)), axis=0)
    title = f"SITL demo, seed 0, policy {tmp_path / ('very-long-folder-name/' * 4)}"
    plots.plot_tracks(tracks, np.array([19]), np.array([[20.0, 20.0, 5.0]]),
                      np.zeros((1, 3)), ["success"], tmp_path / "t.png", title, max_episodes=1)
    fig = figures[0]
    fig.tight_layout()
    fig.canvas.draw()
    box = fig._suptitle.get_window_extent(fig.canvas.get_renderer())
    assert 0 <= box.x0 and box.x1 <= fig.bbox.width and box.y1 <= fig.bbox.height
    assert fig._suptitle.get_text().replace("\n", "") == title  # wrapped, nothing cut
