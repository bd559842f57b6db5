# Two commands set everything up on a fresh machine: `make test` and `make demo`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
REQUIREMENTS := requirements.txt $(wildcard requirements/*.txt)
STAMP := $(VENV)/.installed-$(shell cat $(REQUIREMENTS) setup.py | sha1sum | cut -c1-12)

.PHONY: test test-core test-dds demo bench clean-venv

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
             test/test_node_description.py test/test_cell.py
RELIABILITY_TESTS := $(wildcard test/test_reliability_*.py)
# no DDS in these two: they run in the core's lane
CPU_ONLY_ROS_TESTS := test/test_msgs.py test/test_reliability_core.py
DDS_TESTS := $(filter-out $(CPU_ONLY_ROS_TESTS),$(ROS_TESTS))
DDS_RELIABILITY_TESTS := $(filter-out $(CPU_ONLY_ROS_TESTS),$(RELIABILITY_TESTS))
RERUNS := --reruns 2 --reruns-delay 1

# The groups run one after another, each a pytest process of its own:
# - the compiled collision kernels are compiled once first (numba's disk cache), so that no test
#   process pays for the JIT while it is timed;
# - the DDS tests run apart from the core's, so their nodes and executors cannot slow the core's
#   timed planning; the ROS harness pins their process to one CPU (GIL handoffs to an idle vCPU
#   cost milliseconds on a VM: see docs/architecture.md);
# - the message round trips and the core under random input run with the same rerun guard as
#   the DDS tests, and the reliability tests (the node over DDS under bad input) get a process of
#   their own.
# A DDS test that fails is rerun up to twice (pytest-rerunfailures), as a guard for a loaded
# machine; the reruns are listed in the summary (R), and a test that keeps failing still fails.
# The DDS lane does not run beside the core's: its real-time tests failed when they shared the
# two cores with the core's planning tests.
test: $(STAMP) $(COLCON_STAMP)
	$(PY) -c "from pls_planner.collision import CollisionWorld; from pls_planner.robots import load_robot; CollisionWorld(load_robot())"
	$(MAKE) --no-print-directory test-core
	$(MAKE) --no-print-directory test-dds

test-core: $(STAMP) $(COLCON_STAMP)
	PLS_COLCON=$(abspath $(COLCON_VENV))/bin/colcon $(PY) -m pytest -q test $(addprefix --ignore=,$(ROS_TESTS) $(RELIABILITY_TESTS))
	$(PY) -m pytest -q $(RERUNS) $(CPU_ONLY_ROS_TESTS)

test-dds: $(STAMP)
	$(PY) -m pytest -q $(RERUNS) $(DDS_TESTS)
	$(PY) -m pytest -q $(RERUNS) $(DDS_RELIABILITY_TESTS)

demo: $(STAMP)
	$(PY) -m pls_planner.lab.bench.ros.demo --out out/demo

# one line per benchmark; `pls bench NAME --help` lists each one's options
bench: $(STAMP)
	$(VENV)/bin/pls bench collision
	$(VENV)/bin/pls bench plan
	$(VENV)/bin/pls bench models --backend onnx
	$(VENV)/bin/pls bench models --backend torch

clean-venv:
	rm -rf $(VENV) $(COLCON_VENV)
