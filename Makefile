# rawfield — two commands for a newcomer: `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: setup test demo lint bench clean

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

test: setup
	$(BIN)/ruff check rawfield tests benchmarks
	$(BIN)/python -m pytest -q

demo: setup
	$(BIN)/rawfield demo

lint: setup
	$(BIN)/ruff check rawfield tests benchmarks

bench: setup
	$(BIN)/python benchmarks/isp_bench.py

clean:
	rm -rf $(VENV) build *.egg-info
