# Two entry points: `make demo` runs a demo mission (50 robot processes over an embedded
# Zenoh router, MAVLink vehicles, the range-gated relay), `make test` runs the tests.
# Both create the virtual environment in .venv on first use (python3 >= 3.11 with venv).
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test stress lint bench fig3 clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/swarm up corridor --out out/demo --log-dir out/demo/logs

test: lint
	$(PY) -m pytest

# what `make test` checks before the tests (the import contract runs as a test)
lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

# the whole suite beside two CPU-bound processes, three runs in a row (~15 min a run)
stress: $(STAMP)
	$(PY) bench/stress.py --runs 3

bench: $(STAMP)
	$(PY) bench/bench_step.py
	$(PY) bench/bench_cell.py

fig3: $(STAMP)
	$(VENV)/bin/swarm experiment fig3 --out out/fig3

clean:
	rm -rf $(VENV) out .pytest_cache .ruff_cache .hypothesis .mypy_cache
