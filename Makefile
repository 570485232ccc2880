# rawfield — two commands for a newcomer: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup test test-all test-slow coverage demo lint bench docs clean
# pytest on both cores (pytest-xdist, a file per worker so module fixtures run once; one torch thread a worker;
# files in collection order, the heaviest first: tests/conftest.py HEAVY_FIRST)
PYTEST := $(BIN)/python -m pytest -q -n 2 --dist loadfile --no-loadscope-reorder --durations=15

setup: $(STAMP)

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first, pinned: the CPU build on this disk (anything else pulls a multi-GB CUDA build)
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev]'
	# byte-compile our sources once (pip does it for installed packages): a command then skips compiling them
	$(BIN)/python -m compileall -q rawfield
	touch $(STAMP)

# the default tier (minutes): every module and command; the slow tier (@pytest.mark.slow) needs --runslow
test: setup
	$(BIN)/ruff check rawfield tests benchmarks
	$(PYTEST)

test-all: setup
	$(BIN)/ruff check rawfield tests benchmarks
	$(PYTEST) --runslow

test-slow: setup
	$(PYTEST) --runslow -m slow

coverage: setup
	$(PYTEST) --runslow --cov=rawfield --cov-report=term

docs: setup
	$(BIN)/python -m rawfield.cli._docs > docs/cli.md

demo: setup
	$(BIN)/rawfield demo

lint: setup
	$(BIN)/ruff check rawfield tests benchmarks

bench: setup
	$(BIN)/python benchmarks/isp_bench.py

clean:
	rm -rf $(VENV) build *.egg-info
