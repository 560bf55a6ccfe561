# Two commands on a fresh machine with Python 3.11 and pip:
#   make demo   set up .venv, then run the main job on the built-in mock
#   make test   set up .venv, then run the whole test suite
#   make test-fast  the tests that start no ROS process (the math, the logic, style)
SHELL := /bin/bash
# pipefail: a failing pip must fail the target although its output is filtered.
.SHELLFLAGS := -o pipefail -ec
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.haptic_settle-installed
UV = $(BIN)/uv pip install --quiet --python $(BIN)/python
DEMO_OUT ?= demo_out
# One BLAS thread for all that make runs, its node processes too (haptic_settle/__init__.py).
export OPENBLAS_NUM_THREADS ?= 1

.PHONY: demo test test-fast venv compiled lock clean

venv: $(STAMP)

# pip installs uv (its pin in requirements.lock), uv the rest: it fetches in parallel (the
# set-up from a cold cache 42 -> 19 s here), and it writes the .pyc files of what it installs
# (--compile-bytecode), as pip does.
$(STAMP): requirements.lock setup.py setup.cfg package.xml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --disable-pip-version-check \
	  "$$(grep '^uv==' requirements.lock)" 2>&1 | { grep -v 'is ignored' || true; }
	$(UV) --compile-bytecode -r requirements.lock
	$(UV) --no-deps -e .
	$(BIN)/python -c "import rclpy, rosbags, numpy, scipy, matplotlib"
	touch $(STAMP)

# An editable install is not byte-compiled, and with PYTHONDONTWRITEBYTECODE set (as here)
# every process would compile the package again: about 0.1 s of CPU per node process.
compiled: $(STAMP)
	$(BIN)/python -m compileall -q haptic_settle

demo: compiled
	$(BIN)/haptic-settle demo --out $(DEMO_OUT)

# make test: three passes, all always run (the exit status is a failing pass's):
# 1. in the background under SCHED_IDLE (chrt --idle 0: it gets only the CPU no other process
#    wants), the tests that start no ROS process and need no timely CPU, on FAST_WORKERS xdist
#    workers; its output goes to $(VENV)/test-background.log and is shown at the end;
# 2. meanwhile the serial tests alone (they time the loop or make their own load: the
#    background pass yields them the CPU at once);
# 3. the ros and foreground tests not marked serial on TEST_WORKERS xdist workers (each node test
#    on its own ROS_DOMAIN_ID; the node tests mostly wait on discovery and 1 kHz loops, so
#    more workers than cores).
# test/conftest.py: a file with a module fixture stays on one worker, slow tests first.
# docs/benchmarks.md, Test suite: the figures.
TEST_WORKERS ?= 4
FAST_WORKERS ?= 2
BACKGROUND_LOG := $(VENV)/test-background.log
# The files the serial and the ROS pass collect: those holding their markers' text (each
# process collecting all of them takes 5 s more; test/conftest.py refuses a test marked
# otherwise).
SERIAL_FILES = $(shell grep -l 'mark\.serial' test/test_*.py)
ROS_FILES = $(shell grep -l -e 'mark\.ros' -e 'mark\.foreground' test/test_*.py)

test: compiled
	status=0; \
	chrt --idle 0 $(BIN)/python -m pytest -n $(FAST_WORKERS) --dist loadgroup \
	  --no-loadscope-reorder -m 'not ros and not foreground and not serial' --durations=10 \
	  > $(BACKGROUND_LOG) 2>&1 & background=$$!; \
	trap 'kill $$background 2> /dev/null || true' EXIT; \
	$(BIN)/python -m pytest -m serial --durations=10 $(SERIAL_FILES) || status=$$?; \
	$(BIN)/python -m pytest -n $(TEST_WORKERS) --dist loadgroup --no-loadscope-reorder \
	  -m '(ros or foreground) and not serial' --durations=30 $(ROS_FILES) || status=$$?; \
	wait $$background || status=$$?; \
	echo '== the background pass (tests without ROS processes), $(BACKGROUND_LOG):'; \
	cat $(BACKGROUND_LOG); \
	exit $$status

# make test-fast: what starts no ROS process, on FAST_WORKERS xdist workers (CPU-bound: one a
# core).
test-fast: compiled
	$(BIN)/python -m pytest -n $(FAST_WORKERS) --dist loadgroup --no-loadscope-reorder \
	  -m 'not ros and not slow'

# Rewrite requirements.lock from requirements.txt: what pip resolves for it, every
# distribution pip installs (not the ones bundled inside the ros-* wheels), pinned; pip and
# setuptools stay the venv's own (setuptools 79 breaks distutils' run_setup, test_package).
lock: $(STAMP)
	$(BIN)/python -m pip install --dry-run --ignore-installed --quiet --disable-pip-version-check \
	  --report $(VENV)/lock-report.json -r requirements.txt 2>&1 | { grep -v 'is ignored' || true; }
	$(BIN)/python -c "import json, sys; r = json.load(open('$(VENV)/lock-report.json')); \
	  print('# Every package make installs, pinned (make lock writes it from requirements.txt).'); \
	  print(*sorted(f\"{i['metadata']['name']}=={i['metadata']['version']}\" \
	              for i in r['install'] if i['metadata']['name'] not in ('pip', 'setuptools')), \
	        sep='\\n')" > requirements.lock

clean:
	rm -rf $(VENV) $(DEMO_OUT) build *.egg-info
