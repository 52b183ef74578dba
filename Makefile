# One-command entry points. `make demo` and `make test` each install into .venv first.
# PYTHON is the interpreter that creates the venv; TORCH_SPEC pins the CPU build that this
# project's machines carry on disk (a GPU user installs torch first, see README).
PYTHON ?= python3
VENV ?= .venv
TORCH_SPEC ?= torch==2.13.0
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install test lint demo clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install --quiet "$(TORCH_SPEC)"
	$(PY) -m pip install --quiet -e ".[test]"
	touch $(STAMP)

install: $(STAMP)

lint: $(STAMP)
	$(VENV)/bin/ruff check smartmocap tests benchmarks scripts

test: lint
	$(PY) -m pytest

demo: $(STAMP)
	$(VENV)/bin/smartmocap demo --out demo_output --overwrite

clean:
	rm -rf $(VENV) demo_out demo_output .pytest_cache
