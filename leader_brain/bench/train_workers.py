"""``swarm bench train``'s cost as work grows: our PPO-Exp's time to 95 % with 1 and 2
training workers.

A worker here is a torch thread of the one training process: the learner's update (most of
a run's time) splits its matrix products over the workers, while the rollout's env stays
numpy on one thread. That is what ``swarm train`` can do with a second core
(``OMP_NUM_THREADS=2``; unset, it takes half the usable CPUs). A second *process* would have
to collect the next rollout while the learner updates on the last one, with a policy one
update old: another algorithm, for at most the rollout's share of the time.

The 1-worker figure is the time-to-quality run's own (the bench runs it on one thread); the
2-worker run repeats it with the same seed, cap and checks on two threads.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from leader_brain.learning.threads import torch_threads, usable_cpus

WORKERS = (1, 2)


def worker_scaling(run_ours: Callable[[], dict[str, Any]], one: dict[str, Any]
                   ) -> dict[str, Any]:
    """Time to 95 % and training steps/s per worker count; ``one`` is the 1-worker run's
    result (``t95``, ``steps``, ``train_s``), ``run_ours`` repeats it on the current threads."""
    runs = {1: one}
    for n in WORKERS[1:]:
        with torch_threads(n):
            runs[n] = run_ours()
    t95 = {str(n): r["t95"] for n, r in runs.items()}
    sps = {str(n): r["steps"] / max(r["train_s"], 1e-9) for n, r in runs.items()}
    one_s, two_s = runs[1]["t95"], runs[2]["t95"]
    return {
        "workers_usable_cpus": usable_cpus(),
        "ours_time_to_95_s_by_workers": t95,
        "ours_train_steps_per_s_by_workers": sps,
        # > 1: two workers reach 95 % sooner; null unless both reached it.
        "workers_time_to_95_speedup": (one_s / two_s if one_s is not None and two_s is not None
                                       else None),
        "workers_steps_per_s_speedup": sps["2"] / sps["1"],
    }


def format_worker_scaling(r: dict[str, Any]) -> list[str]:
    """The printout's lines for :func:`worker_scaling` (none if it did not run)."""
    if "ours_time_to_95_s_by_workers" not in r:
        return []
    cap = r["cap_s"]
    times = ", ".join(
        f"{n} worker{'s' if n != '1' else ''} "
        + (f"{t:.1f} s" if t is not None else f"> {cap:.0f} s (not reached)")
        for n, t in r["ours_time_to_95_s_by_workers"].items())
    speed = r["workers_time_to_95_speedup"]
    return [f"ours to 95 % by training workers (torch threads, {r['workers_usable_cpus']} "
            f"CPUs): {times}; speed-up {f'{speed:.2f}' if speed is not None else 'n/a'} "
            f"(steps/s {r['workers_steps_per_s_speedup']:.2f})"]
