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

ROS_TESTS := test/test_msgs.py test/test_node.py test/test_bags.py
RELIABILITY_TESTS := test/test_reliability.py

# The DDS tests run in their own pytest process, so their nodes and executors cannot slow the
# timed planning tests of the core. A DDS test that fails is rerun up to twice (pytest-rerunfailures):
# several assert on message timing over real DDS and fail now and then on a loaded 2-core machine;
# the reruns are listed in the summary (R), and a test that keeps failing still fails. The reliability
# tests get a process of their own: after test_node.py in the same process some of them failed every
# time (an interaction between the tests' nodes, not yet found), alone they pass.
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
