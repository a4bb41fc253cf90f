"""Training's torch threads: the user's OMP_NUM_THREADS, else every usable CPU; a bad value
is a one-line error naming it; the caller's count comes back after a run."""

from __future__ import annotations

import pytest
import torch

from leader_brain.errors import UserError
from leader_brain.learning.threads import torch_threads, training_threads, usable_cpus


def test_omp_num_threads_wins_and_unset_takes_every_usable_cpu() -> None:
    assert training_threads({"OMP_NUM_THREADS": "3"}) == 3
    assert training_threads({}) == usable_cpus() >= 1
    assert training_threads({"OMP_NUM_THREADS": " "}) == usable_cpus()


@pytest.mark.parametrize("raw", ["0", "-2", "two"])
def test_a_bad_thread_count_names_what_was_written(raw: str) -> None:
    with pytest.raises(UserError, match=f"OMP_NUM_THREADS='{raw}'"):
        training_threads({"OMP_NUM_THREADS": raw})


def test_the_callers_thread_count_is_restored() -> None:
    before = torch.get_num_threads()
    with torch_threads(2):
        assert torch.get_num_threads() == 2
    assert torch.get_num_threads() == before
