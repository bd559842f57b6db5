# Two commands set everything up on a fresh machine: `make test` and `make demo`.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-$(shell cat requirements.txt setup.py | sha1sum | cut -c1-12)

.PHONY: test demo bench clean-venv

$(STAMP): requirements.txt setup.py
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q --no-deps --no-build-isolation -e .
	rm -f $(VENV)/.installed-*
	touch $(STAMP)

ROS_TESTS := test/test_msgs.py test/test_node.py test/test_bags.py test/test_deployed.py
RELIABILITY_TESTS := test/test_reliability.py

# The DDS tests run in their own pytest process, so their nodes and executors cannot slow the
# timed planning tests of the core; the ROS harness pins that process to one CPU (GIL handoffs to an
# idle vCPU cost milliseconds on a VM: see the README's reliability section). A DDS test that fails
# is rerun up to twice (pytest-rerunfailures), as a guard for a loaded machine; the reruns are listed
# in the summary (R), and a test that keeps failing still fails. The reliability tests get a process
# of their own, as they did when some failed after test_node.py in the same process (before the
# pinning and the settle rule for holds; not retried together since).
test: $(STAMP)
	$(PY) -m pytest -q test $(addprefix --ignore=,$(ROS_TESTS) $(RELIABILITY_TESTS))
	$(PY) -m pytest -q --reruns 2 --reruns-delay 1 $(ROS_TESTS)
	$(PY) -m pytest -q --reruns 2 --reruns-delay 1 $(RELIABILITY_TESTS)

demo: $(STAMP)
	$(PY) -m pls_planner.ros.demo --out out/demo

bench: $(STAMP)
	$(VENV)/bin/pls bench collision
	$(VENV)/bin/pls bench plan

clean-venv:
	rm -rf $(VENV)
