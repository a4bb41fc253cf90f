"""How many torch threads a training run takes: ``OMP_NUM_THREADS`` when the user set it,
else half the CPUs this process may run on (at least one).

The update is most of a PPO run's time and its matrix products split over threads; the
rollout's env is numpy on one thread either way. Not every CPU by default: torch's threads
wait for each other at every small product, so a core another job takes turns the gain into
a loss many times larger. On the 2-core development machine, 16,384 PPO-Exp steps took 24.5
and 24.6 s on one thread, and 22.6 s on two when the machine was otherwise idle but 105.8 s
with one other job running (load average 3.4). A seeded run repeats itself bit for bit at
the same thread count; another count may round differently (the kernels split their sums
by thread), so the count is part of what makes a run reproducible.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager

import torch

from leader_brain.errors import UserError

THREADS_ENV = "OMP_NUM_THREADS"


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def default_threads() -> int:
    """Half of :func:`usable_cpus`, at least one (module doc)."""
    return max(1, usable_cpus() // 2)


def training_threads(environ: Mapping[str, str] | None = None) -> int:
    """``OMP_NUM_THREADS`` if set (a positive integer), else :func:`default_threads`."""
    env = os.environ if environ is None else environ
    raw = env.get(THREADS_ENV, "").strip()
    if not raw:
        return default_threads()
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise UserError(f"{THREADS_ENV}={raw!r}: must be a positive integer (or unset for "
                        f"{default_threads()} of the {usable_cpus()} CPUs)")
    return n


@contextmanager
def torch_threads(n: int) -> Iterator[int]:
    """Run the block on ``n`` torch threads, then restore the caller's count."""
    if n < 1:
        raise ValueError(f"torch threads must be >= 1, got {n}")
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield n
    finally:
        torch.set_num_threads(before)
