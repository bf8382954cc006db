# mrslam — newcomer targets: `make run` and `make test` each build .venv when it is missing.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
OUT    ?= results

.PHONY: run test test-fast lint bench docs clean bytecode

$(BIN)/activate:
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip

$(VENV)/.installed: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install --quiet -e .
	touch $@

$(VENV)/.installed-test: pyproject.toml | $(BIN)/activate
	$(BIN)/pip install --quiet -e ".[test]"
	touch $(VENV)/.installed $@

# FastSLAM's kernels, built ahead of time once at set-up (not in a run's first tick; no Numba
# at run time); again when their source changes
$(VENV)/.kernels: src/mrslam/slam/_kernels.py src/mrslam/slam/_linalg.py src/mrslam/slam/aot.py | $(VENV)/.installed
	$(BIN)/python -m mrslam.compile_kernels
	touch $@

# the package's bytecode, brought up to date at every set-up (0.07 s when it is): a Python
# that does not write bytecode itself (PYTHONDONTWRITEBYTECODE) would otherwise compile every
# module of mrslam again in every run (a quarter of a second of a warm simulate)
bytecode: $(VENV)/.installed
	$(BIN)/python -m compileall -q src/mrslam

run: $(VENV)/.installed $(VENV)/.kernels bytecode
	$(BIN)/mrslam run configs/two_robots.toml --out $(OUT)/two_robots
	$(BIN)/mrslam plan $(OUT)/two_robots --goal 40 -45 --planner all

test: $(VENV)/.installed-test $(VENV)/.kernels bytecode
	$(BIN)/python -m pytest -n 2 -q

test-fast: $(VENV)/.installed-test $(VENV)/.kernels
	$(BIN)/python -m pytest -n 2 -q -m "not slow"

lint: $(VENV)/.installed-test
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy

bench: $(VENV)/.installed-test $(VENV)/.kernels bytecode
	$(BIN)/python benchmarks/run_all.py --out BENCHMARKS.md

docs: $(VENV)/.installed-test
	$(BIN)/python docs/make_docs.py

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache .mypy_cache .ruff_cache
