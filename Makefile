# One-command entry points. `make demo` and `make test` each install into .venv first.
# PYTHON is the interpreter that creates the venv; TORCH_SPEC pins the CPU build that this
# project's machines carry on disk (a GPU user installs torch first, see README).
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install test lint demo bench clean detector

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install --quiet "$(TORCH_SPEC)"
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

# ruff, then the layering contracts of pyproject.toml ([tool.importlinter]; docs/ARCHITECTURE.md)
lint: $(STAMP)
	$(VENV)/bin/ruff check smartmocap tests benchmarks scripts
	$(VENV)/bin/lint-imports

test: lint
	$(PY) -m pytest

demo: $(STAMP)
	$(VENV)/bin/smartmocap demo --out demo_output --overwrite

# MediaPipe for `smartmocap detect` in its own venv, ~/.smartmocap-mediapipe (where detect looks by
# default; docs/DETECT.md). Exits 0 with the reason when it cannot install (the real-detector test skips).
detector:
	PYTHON="$(PYTHON)" bash .ci/install_mediapipe.sh

# The benchmarks (not tests; about an hour on 2 CPU cores). They need the imported Bandai-Namco
# clips (README, "Getting the motion data") in BENCH_DATA, and splice their tables into
# benchmarks/RESULTS.md between its BEGIN/END markers (benchmarks/update_results.py).
BENCH_DATA ?= --data data/bandai_processed --data data/bandai2_processed
BENCH_OUT ?= runs/bench

bench: $(STAMP)
	mkdir -p $(BENCH_OUT)
	$(PY) benchmarks/paper_tables.py $(BENCH_DATA) --clips 1 --frames 150 --authors-frames 50 \
		--workdir $(BENCH_OUT)/paper_tables --json $(BENCH_OUT)/paper_tables.json --md $(BENCH_OUT)/paper_tables.md
	$(PY) benchmarks/update_results.py --section paper_tables --from $(BENCH_OUT)/paper_tables.md
	$(PY) benchmarks/fit.py $(BENCH_DATA) --clips 2 --frames 150 \
		--workdir $(BENCH_OUT)/fit --json $(BENCH_OUT)/fit.json --md $(BENCH_OUT)/fit.md
	$(PY) benchmarks/update_results.py --section fit --from $(BENCH_OUT)/fit.md

clean:
	rm -rf $(VENV) demo_out demo_output .pytest_cache
