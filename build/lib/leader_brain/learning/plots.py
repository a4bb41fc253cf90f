"""Figures: formation tracks in the style of the paper's Figure 8."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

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
        ax.add_patch(plt.Circle(target[e, :2], target[e, 2], fill=False, ls="--", color="k"))
        if obstacle[e, 2] > 0:
            ax.add_patch(plt.Circle(obstacle[e, :2], obstacle[e, 2], color="0.6", alpha=0.6))
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x / m (east)")
        ax.set_ylabel("y / m (north)")
        ax.set_title(f"episode {e}: {outcomes[e]}")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="lower right")
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
