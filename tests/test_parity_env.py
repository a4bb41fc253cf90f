"""The parity reruns of ``make test`` get the kernels and threads they ask for.

Each rerun sets environment variables (see the Makefile) before torch, numpy and
onnxruntime load; were one ignored, that rerun would repeat the normal run and prove nothing.
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.parity


def _openblas() -> ctypes.CDLL | None:
    """numpy's bundled OpenBLAS (the PyPI wheels' layout), or None elsewhere."""
    libs = sorted((Path(np.__file__).parent.parent / "numpy.libs").glob("libscipy_openblas*"))
    return ctypes.CDLL(str(libs[0])) if libs else None


def test_torch_runs_the_requested_kernels_and_threads() -> None:
    if not {"OMP_NUM_THREADS", "ATEN_CPU_CAPABILITY"} & set(os.environ):
        pytest.skip("not a parity rerun: nothing requested")
    import torch

    threads = os.environ.get("OMP_NUM_THREADS")
    if threads is not None:
        assert torch.get_num_threads() == int(threads)
    cap = os.environ.get("ATEN_CPU_CAPABILITY")
    if cap is not None:
        # a CPU without the requested instructions falls back to the portable kernels
        assert torch.backends.cpu.get_cpu_capability() in (cap.upper(), "DEFAULT")


def test_numpy_blas_runs_the_requested_threads() -> None:
    lib = _openblas()
    if lib is None:
        pytest.skip("numpy without its bundled OpenBLAS")
    threads = os.environ.get("OPENBLAS_NUM_THREADS")
    if threads is None:
        pytest.skip("not the single-thread rerun")
    assert lib.scipy_openblas_get_num_threads64_() == int(threads)
