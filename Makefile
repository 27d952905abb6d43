# Quick start: `make demo` (set up .venv, install, run the end-to-end demo) and `make test`.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# The CPU build of torch; override e.g. TORCH_SPEC='torch>=2.4' to take whatever your index offers.
TORCH_SPEC ?= torch==2.13.0
# What each target needs: the demo the simulator alone; the tests every extra (surfaces, Ray, the import formats, pytest).
DEMO_EXTRAS := sim
TEST_EXTRAS := sim,kinematics,surface,dev,cluster,lerobot,robomimic,rosbag,view,diffusion
DEMO_STAMP := $(VENV)/.nfmp-installed-demo
TEST_STAMP := $(VENV)/.nfmp-installed-test
# Not named PIP_*: pip reads PIP_<OPTION> from the environment, and make exports command-line variables.
PIP_FLAGS ?= -q

.PHONY: demo test test-browser install benchmark clean

install: $(TEST_STAMP)

$(PY):
	$(PYTHON) -m venv $(VENV)

$(DEMO_STAMP): pyproject.toml | $(PY)
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install $(PIP_FLAGS) "$(TORCH_SPEC)"
	$(PY) -m pip install $(PIP_FLAGS) -e ".[$(DEMO_EXTRAS)]"
	touch $(DEMO_STAMP)

$(TEST_STAMP): pyproject.toml | $(PY)
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install $(PIP_FLAGS) "$(TORCH_SPEC)"
	$(PY) -m pip install $(PIP_FLAGS) -e ".[$(TEST_EXTRAS)]"
	touch $(TEST_STAMP) $(DEMO_STAMP)

demo: $(DEMO_STAMP)
	$(PY) -m nfmp demo --out demo_output

# The browser check of nfmp view needs Debian's chromium (apt-get install -y chromium); without it, it is skipped.
CHROMIUM ?= $(shell command -v chromium || command -v chromium-browser)

test: $(TEST_STAMP)
	$(PY) -m pytest -q --ignore=tests/test_view_browser.py
ifneq ($(CHROMIUM),)
	$(MAKE) test-browser
else
	@echo "skipped tests/test_view_browser.py: no chromium (apt-get install -y chromium, then make test-browser)"
endif

test-browser: $(TEST_STAMP)
	$(PY) -m pip install $(PIP_FLAGS) -e ".[$(TEST_EXTRAS),browser]"
	NFMP_CHROMIUM=$(CHROMIUM) $(PY) -m pytest -q tests/test_view_browser.py

benchmark: $(TEST_STAMP)
	$(PY) benchmarks/bench_core.py

clean:
	rm -rf $(VENV) demo_output .pytest_cache
