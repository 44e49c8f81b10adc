# One entry point for people and CI. `make demo` and `make test` are the README's quickstart.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
QUICKSTART_SCAN ?= samples/milk.pcd
OUT ?= out/quickstart

.PHONY: setup demo test test-fast lint clean

$(BIN)/c2r3d: pyproject.toml
	scripts/install_system_deps.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first, pinned: the CPU wheel on disk; a range would pull a multi-GB CUDA build
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev]'
	touch $(BIN)/c2r3d

setup: $(BIN)/c2r3d

## demo: set everything up, then reconstruct the shipped sample scan (no server): GLB + PLY + metrics JSON
demo: setup
	$(BIN)/c2r3d reconstruct $(QUICKSTART_SCAN) -o $(OUT)/mesh.glb --ply --metrics $(OUT)/metrics.json
	@echo "wrote $(OUT)/mesh.glb, $(OUT)/mesh.ply and $(OUT)/metrics.json"

## test: the whole test suite (the command CI runs)
test: setup
	scripts/run_tests.sh

## test-fast: skip tests marked slow or integration
test-fast: setup
	$(BIN)/pytest -q -m "not slow and not integration"

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/lint-imports

clean:
	rm -rf out .pytest_cache
