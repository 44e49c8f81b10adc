# One entry point for people and CI. `make demo` and `make test` are the README's quickstart.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
QUICKSTART_SCAN ?= samples/milk.pcd
OUT ?= out/quickstart

.PHONY: setup demo test test-fast lint lock upgrade-check clean

$(BIN)/c2r3d: pyproject.toml requirements/lock.txt
	scripts/install_system_deps.sh
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	# exactly the locked versions, hash-checked (torch: the CPU wheel); then the project itself, no deps
	$(BIN)/python -m pip install -q --require-hashes --no-deps -r requirements/lock.txt
	# the editable install's "folders named like the package" notice is setuptools' own, not ours
	PYTHONWARNINGS=ignore $(BIN)/python -m pip install -q --no-deps --no-build-isolation -e .
	$(BIN)/python -m pip check
	touch $(BIN)/c2r3d

# the Khronos glTF-Validator that the export tests run (versions locked in package-lock.json)
GLTF_VALIDATOR := tools/gltf-validator/node_modules/.package-lock.json
$(GLTF_VALIDATOR): tools/gltf-validator/package-lock.json $(BIN)/c2r3d
	npm ci --prefix tools/gltf-validator --no-audit --no-fund --silent

setup: $(BIN)/c2r3d $(GLTF_VALIDATOR)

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
	$(BIN)/mypy
	$(BIN)/python scripts/check_licences.py

## lock: re-resolve requirements/lock.txt from pyproject.toml's ranges (commit the result with its figures)
lock: setup
	UV=$(BIN)/uv scripts/lock.sh

## upgrade-check: resolve the newest allowed versions into a scratch venv, run the suite and the quick bench there
upgrade-check: setup
	UV=$(BIN)/uv scripts/upgrade_check.sh

clean:
	rm -rf out .pytest_cache
