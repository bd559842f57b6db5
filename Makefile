# Two commands set everything up on a fresh machine: `make test` and `make demo`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
REQUIREMENTS := requirements.txt $(wildcard requirements/*.txt)
STAMP := $(VENV)/.installed-$(shell cat $(REQUIREMENTS) setup.py | sha1sum | cut -c1-12)

.PHONY: test demo bench clean-venv

$(STAMP): $(REQUIREMENTS) setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	rm -f $(VENV)/.installed-*
	touch $(STAMP)

# colcon for the install check (test/test_install.py), in a venv of its own
COLCON_VENV := .venv-colcon
COLCON_STAMP := $(COLCON_VENV)/.installed-$(shell cat requirements/colcon.txt | sha1sum | cut -c1-12)

$(COLCON_STAMP): requirements/colcon.txt
	test -x $(COLCON_VENV)/bin/python || $(PYTHON) -m venv $(COLCON_VENV)
	$(COLCON_VENV)/bin/python -m pip install -q -r requirements/colcon.txt
	rm -f $(COLCON_VENV)/.installed-*
	touch $(COLCON_STAMP)

ROS_TESTS := test/test_msgs.py test/test_node.py test/test_bags.py test/test_deployed.py test/test_node_process.py \
             test/test_node_description.py
RELIABILITY_TESTS := $(wildcard test/test_reliability_*.py)

# The DDS tests run in their own pytest process, so their nodes and executors cannot slow the
# timed planning tests of the core; the ROS harness pins that process to one CPU (GIL handoffs to an
# idle vCPU cost milliseconds on a VM: see docs/architecture.md). A DDS test that fails is rerun up
# to twice (pytest-rerunfailures), as a guard for a loaded machine; the reruns are listed in the
# summary (R), and a test that keeps failing still fails. The reliability tests (the core under
# random input, and the node over DDS under bad input) get a process of their own.
test: $(STAMP) $(COLCON_STAMP)
	PLS_COLCON=$(abspath $(COLCON_VENV))/bin/colcon $(PY) -m pytest -q test $(addprefix --ignore=,$(ROS_TESTS) $(RELIABILITY_TESTS))
	$(PY) -m pytest -q --reruns 2 --reruns-delay 1 $(ROS_TESTS)
	$(PY) -m pytest -q --reruns 2 --reruns-delay 1 $(RELIABILITY_TESTS)

demo: $(STAMP)
	$(PY) -m pls_planner.ros.demo --out out/demo

# one line per benchmark; `pls bench NAME --help` lists each one's options
bench: $(STAMP)
	$(VENV)/bin/pls bench collision
	$(VENV)/bin/pls bench plan
	$(VENV)/bin/pls bench models --backend onnx
	$(VENV)/bin/pls bench models --backend torch

clean-venv:
	rm -rf $(VENV) $(COLCON_VENV)
