# Quick start: `make demo` (set up .venv, install, run the end-to-end demo) and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# The CPU build of torch; override e.g. TORCH_SPEC='torch>=2.4' to take whatever your index offers.
TORCH_SPEC ?= torch==2.13.0
STAMP := $(VENV)/.nfmp-installed
# Not named PIP_*: pip reads PIP_<OPTION> from the environment, and make exports command-line variables.
PIP_FLAGS ?= -q

.PHONY: demo test install benchmark clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install $(PIP_FLAGS) "$(TORCH_SPEC)"
	$(PY) -m pip install $(PIP_FLAGS) -e ".[sim,surface,dev,cluster]"
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m nfmp demo --out demo_output

test: $(STAMP)
	$(PY) -m pytest -q

benchmark: $(STAMP)
	$(PY) benchmarks/bench_core.py

clean:
	rm -rf $(VENV) demo_output .pytest_cache
