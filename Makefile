# Two commands on a fresh machine with Python 3.11 and pip:
#   make demo   set up .venv, then run the main job on the built-in mock
#   make test   set up .venv, then run the whole test suite
SHELL := /bin/bash
# pipefail: a failing pip must fail the target although its output is filtered.
.SHELLFLAGS := -o pipefail -ec
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.haptic_settle-installed
DEMO_OUT ?= demo_out

.PHONY: demo test venv clean

venv: $(STAMP)

$(STAMP): requirements.txt setup.py setup.cfg package.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --upgrade pip
	$(BIN)/python -m pip install --quiet --disable-pip-version-check -r requirements.txt 2>&1 \
	  | { grep -v 'is ignored' || true; }
	$(BIN)/python -m pip install --quiet --disable-pip-version-check --no-deps -e .
	$(BIN)/python -c "import rclpy, rosbags, numpy, scipy, matplotlib"
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/haptic-settle demo --out $(DEMO_OUT)

test: $(STAMP)
	$(BIN)/python -m pytest

clean:
	rm -rf $(VENV) $(DEMO_OUT) build *.egg-info
