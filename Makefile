PY ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint policy policy-change policy-obstacle clean-venv

$(STAMP): pyproject.toml constraints.txt
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip -c constraints.txt
	$(BIN)/pip install -q -c constraints.txt -e '.[train,dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/swarm demo

# The numeric parity tests (numpy vs torch vs onnxruntime, bit-equal numpy paths) again with
# torch on its portable kernels and numpy's BLAS on its AVX2 ones (where the CPU has AVX2),
# then torch and numpy's ufuncs on AVX2 (as on an AMD EPYC) and numpy's BLAS portable, then on
# one thread: each sums in another order, so a tolerance measured on one CPU fails there
# (tests/float32_bound.py derives them).
# (only the files holding parity tests: collecting the whole suite would double the time)
PARITY = $(BIN)/python -m pytest -q -x -p no:cacheprovider -m parity \
    $(shell grep -l 'mark.parity' tests/test_*.py)
NUMPY_AVX2 = $(if $(shell grep -qw avx2 /proc/cpuinfo 2>/dev/null && echo y),OPENBLAS_CORETYPE=Haswell)

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q -x
	ATEN_CPU_CAPABILITY=default MKL_ENABLE_INSTRUCTIONS=SSE4_2 $(NUMPY_AVX2) $(PARITY)
	ATEN_CPU_CAPABILITY=avx2 MKL_ENABLE_INSTRUCTIONS=AVX2 NPY_DISABLE_CPU_FEATURES=X86_V4 \
	    OPENBLAS_CORETYPE=Prescott $(PARITY)
	OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 $(PARITY)

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

# The shipped policies were trained on one torch thread; swarm train would otherwise take every
# CPU, and another thread count sums in another order (another policy from the same seed).
policy: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/swarm train --algo ppo-exp --task keep --preset default-policy --seed 1 --out runs/default-policy --force --val-every 10
	$(BIN)/swarm export runs/default-policy --to leader_brain/runtime/policies/keep

policy-change: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/swarm train --preset change-policy --seed 1 --out runs/change-policy --force
	$(BIN)/swarm export runs/change-policy --to leader_brain/runtime/policies/change

policy-obstacle: $(STAMP)
	OMP_NUM_THREADS=1 $(BIN)/swarm train --preset obstacle-policy --seed 1 --out runs/obstacle-policy --force
	$(BIN)/swarm export runs/obstacle-policy --to leader_brain/runtime/policies/obstacle

clean-venv:
	rm -rf $(VENV)
