# dronet-collect: the README's two commands are `make test` and `make demo`.
# Both are self-sufficient on a fresh machine with Python 3.11 and the package registries.

PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed-stamp
# PyTorch for the torch extra: the local CPU wheel (PIP_FIND_LINKS) and nothing else; pinned
# with its local version so pip fails rather than fetch another build
TORCH  ?= torch==2.13.0+cpu

.PHONY: test check bench demo fuzz system-deps clean

## test: install everything a fresh machine lacks, then run every gate
test: system-deps $(STAMP)
	@echo "== ruff ==" && $(BIN)/ruff check . && $(BIN)/ruff format --check .
	@echo "== mypy --strict ==" && $(BIN)/mypy
	@echo "== import boundaries (import-linter) ==" && $(BIN)/lint-imports
	@echo "== pytest ==" && $(BIN)/pytest

## check: the fast gates only (no system packages, no slow tests)
check: $(STAMP)
	$(BIN)/ruff check . && $(BIN)/ruff format --check . && $(BIN)/mypy && $(BIN)/lint-imports
	$(BIN)/pytest -m "not slow" -q

## demo: the main job with no drone: emulate + record 6 flights, build the dataset (~2 min)
demo: $(STAMP)
	$(BIN)/dronet-collect demo --out demo-output

## fuzz: the decoders' open-ended fuzz campaign (random seeds; the test command's is derandomized)
fuzz: $(STAMP)
	DRONET_FUZZ_EXAMPLES=$${DRONET_FUZZ_EXAMPLES:-20000} $(BIN)/pytest -q -p no:cacheprovider --timeout=0 tests/faults/test_fuzz_decoders.py tests/collector/test_jpeg_check_walk.py

## bench: run every benchmark one after the other and regenerate docs/benchmarks.md
bench: $(STAMP)
	$(BIN)/python benchmarks/run_all.py

$(STAMP): pyproject.toml collector/camera/_jpegscan.c
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q --only-binary=:all: '$(TORCH)'
	$(BIN)/python -m pip install -q -e '.[test,torch]'
	touch $(STAMP)

## system-deps: Debian packages the tests need (Chromium for the GUI tests), when run as root
system-deps:
	@bash scripts/install-system-deps.sh

clean:
	rm -rf $(VENV) .mypy_cache .ruff_cache .pytest_cache
