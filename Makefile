# The two commands: `make demo` (set up, then run the main job) and `make test` (set up, then lint and test).
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: setup demo test test-slow bench model-check lint clean

setup: $(STAMP)

$(STAMP): setup.py
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "needs $(PYTHON) on PATH"; exit 1; }
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q torch==2.13.0
	$(PY) -m pip install -q -e ".[dev,ray]"
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/legrepurpose demo --out results/demo --urdf-reference urdf

# Stance height, drop settling and an open-loop trot of four designs: the model's numbers, rerun after a change.
model-check: $(STAMP)
	$(VENV)/bin/legrepurpose model-check --designs 0 2 8 11 --out results/model_check

lint: $(STAMP)
	$(VENV)/bin/ruff check .

test: $(STAMP) lint
	$(PY) -m pytest -q

test-slow: $(STAMP)
	$(PY) -m pytest -q -m slow

bench: $(STAMP)
	$(PY) scripts/bench_sim.py --json results/bench_sim.json
	$(PY) scripts/bench_env.py --json results/bench_env.json
	$(PY) scripts/bench_eval.py --json results/bench_eval.json

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache
