"""Training's torch threads: the user's OMP_NUM_THREADS, else half the usable CPUs; a bad value
is a one-line error naming it; the caller's count comes back after a run."""

from __future__ import annotations

import pytest
import torch

from leader_brain.errors import UserError
from leader_brain.learning.threads import (
    default_threads,
    torch_threads,
    training_threads,
    usable_cpus,
)


def test_omp_num_threads_wins_and_unset_takes_half_the_usable_cpus() -> None:
    assert training_threads({"OMP_NUM_THREADS": "3"}) == 3
    assert training_threads({}) == default_threads() == max(1, usable_cpus() // 2)
    assert training_threads({"OMP_NUM_THREADS": " "}) == default_threads()


@pytest.mark.parametrize("raw", ["0", "-2", "two"])
def test_a_bad_thread_count_names_what_was_written(raw: str) -> None:
    with pytest.raises(UserError, match=f"OMP_NUM_THREADS='{raw}'"):
        training_threads({"OMP_NUM_THREADS": raw})


def test_the_callers_thread_count_is_restored() -> None:
    before = torch.get_num_threads()
    with torch_threads(2):
        assert torch.get_num_threads() == 2
    assert torch.get_num_threads() == before
