"""Figures: formation tracks (the paper's Figures 8 and 11), states against time (Figures
9 and 10c/d), robustness heat maps."""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402

TITLE_CHARS_PER_IN = 11
"""characters of a 12 pt title that fit in an inch of figure, with a margin"""


def _save(fig: Figure, path: Path) -> Path:
    """Lay out, write as PNG (creating the folder) and release a figure."""
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


UAV_LABELS = ("Leader", "Follower 1", "Follower 2", "Follower 3", "Follower 4", "Follower 5")


def plot_tracks(tracks_m: np.ndarray, lengths: np.ndarray, target: np.ndarray,
                obstacle: np.ndarray, outcomes: list[str], path: Path, title: str,
                max_episodes: int = 4) -> Path:
    """Draw the tracks ``(T+1, N, 6, 2)`` of the first episodes, one panel each."""
    k = min(max_episodes, tracks_m.shape[1])
    fig, axes = plt.subplots(1, k, figsize=(4.2 * k, 5.2), squeeze=False)
    for e, ax in enumerate(axes[0]):
        steps = int(lengths[e]) + 1
        for i, label in enumerate(UAV_LABELS):
            xy = tracks_m[:steps, e, i]
            ax.plot(xy[:, 0], xy[:, 1], lw=1.6 if i == 0 else 1.0, label=label)
            ax.plot(xy[-1, 0], xy[-1, 1], "o", ms=3, color=ax.lines[-1].get_color())
        ax.add_patch(Circle((target[e, 0], target[e, 1]), target[e, 2], fill=False, ls="--",
                            color="k"))
        if obstacle[e, 2] > 0:
            ax.add_patch(Circle((obstacle[e, 0], obstacle[e, 1]), obstacle[e, 2], color="0.6",
                                alpha=0.6))
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x / m (east)")
        ax.set_ylabel("y / m (north)")
        ax.set_title(f"episode {e}: {outcomes[e]}")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="lower right")
    # a title wider than the figure would be cut at both edges: wrap it to the width
    fig.suptitle("\n".join(textwrap.wrap(title, width=int(TITLE_CHARS_PER_IN * 4.2 * k))))
    return _save(fig, path)


def plot_robustness(rows: list[dict[str, Any]], pilots: Sequence[str], path: Path,
                    title: str) -> Path:
    """A heat map of success rate: one row per grid point, one column per pilot."""
    rate = np.array([[r[p]["success_rate"] for p in pilots] for r in rows])
    fig, ax = plt.subplots(figsize=(2.2 + 1.6 * len(pilots), 0.9 + 0.32 * len(rows)))
    im = ax.imshow(rate, cmap="RdYlGn", vmin=0.0, vmax=1.0, aspect="auto")
    for (i, j), v in np.ndenumerate(rate):
        ax.text(j, i, f"{100 * v:.0f}", ha="center", va="center", fontsize=7)
    ax.set_xticks(range(len(pilots)), [p[:24] for p in pilots], fontsize=8)
    ax.set_yticks(range(len(rows)), [r["point"][:60] for r in rows], fontsize=7)
    fig.colorbar(im, ax=ax, label="success rate")
    ax.set_title(title, fontsize=9)
    return _save(fig, path)


def plot_states(tracks: np.ndarray, length: int, dt_s: float, path: Path, title: str) -> Path:
    """Heading, speed and x of every UAV against time for episode 0 of ``tracks``
    ``(T+1, N, 6, 6)``: the paper's Figure 9 (heading, speed) and 10c/d (x, change task)."""
    states = tracks[:length + 1, 0]
    t = np.arange(states.shape[0]) * dt_s
    panels = (("heading / deg (ccw from east)", np.degrees(np.unwrap(states[..., 2], axis=0))),
              ("speed / (m/s)", states[..., 4]), ("x / m (east)", states[..., 0]))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, (label, y) in zip(axes, panels, strict=True):
        for i, name in enumerate(UAV_LABELS):
            ax.plot(t, y[:, i], lw=1.6 if i == 0 else 1.0, label=name)
        ax.set(xlabel="time / s", ylabel=label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)

