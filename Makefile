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

test: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy
	$(BIN)/python -m pytest -q -x

lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

policy: $(STAMP)
	$(BIN)/swarm train --algo ppo-exp --task keep --preset default-policy --seed 1 --out runs/default-policy --force --val-every 10
	$(BIN)/swarm export runs/default-policy --to leader_brain/runtime/policies/keep

policy-change: $(STAMP)
	$(BIN)/swarm train --preset change-policy --seed 1 --out runs/change-policy --force
	$(BIN)/swarm export runs/change-policy --to leader_brain/runtime/policies/change

policy-obstacle: $(STAMP)
	$(BIN)/swarm train --preset obstacle-policy --seed 1 --out runs/obstacle-policy --force
	$(BIN)/swarm export runs/obstacle-policy --to leader_brain/runtime/policies/obstacle

clean-venv:
	rm -rf $(VENV)
