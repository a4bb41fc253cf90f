"""Seeded random leader views for the controller tests."""

from __future__ import annotations

import numpy as np

from leader_brain.runtime.view import LeaderView


def random_views(seed: int, n: int = 256) -> LeaderView:
    """Seeded random views: formations scattered around the leader, obstacles mostly ahead."""
    r = np.random.default_rng(seed)
    own = np.column_stack([r.normal(0, 50, n), r.normal(0, 50, n), r.uniform(-np.pi, np.pi, n),
                           r.normal(0, 0.3, n), r.uniform(10, 25, n), r.normal(0, 0.2, n)])
    fol = own[:, None, :] + np.concatenate(
        [r.normal(0, 25, (n, 5, 2)), r.normal(0, 0.5, (n, 5, 1)), r.normal(0, 0.2, (n, 5, 1)),
         r.normal(0, 3, (n, 5, 1)), r.normal(0, 0.1, (n, 5, 1))], -1)
    age = r.uniform(0, 1, (n, 5))
    ref = r.uniform(-np.pi, np.pi, n)
    tgt = np.column_stack([r.normal(300, 200, n), r.normal(0, 200, n), np.full(n, 40.0)])
    obs = np.column_stack([own[:, 0] + r.normal(100, 30, n), own[:, 1] + r.normal(0, 30, n),
                           np.where(r.uniform(size=n) < 0.7, r.uniform(10, 40, n), 0.0)])
    return LeaderView(own, fol, age, ref, tgt, obs, r.normal(0, 2, (n, 2)))
