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

ROS_TESTS := test/test_msgs.py test/test_node.py test/test_bags.py test/test_reliability.py

# The DDS tests run in their own pytest process, so their nodes and executors cannot slow the
# timed planning tests of the core.
test: $(STAMP)
	$(PY) -m pytest -q test $(addprefix --ignore=,$(ROS_TESTS))
	$(PY) -m pytest -q $(ROS_TESTS)

demo: $(STAMP)
	$(PY) -m pls_planner.ros.demo --out out/demo

bench: $(STAMP)
	$(VENV)/bin/pls bench collision
	$(VENV)/bin/pls bench plan

clean-venv:
	rm -rf $(VENV)
