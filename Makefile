# Two commands for a newcomer:  `make demo`  and  `make test`.
# ROS_WHEELS=0 uses a system ROS 2 (source its setup.bash first) instead of the PyPI wheels.
VENV ?= .venv
ROS_WHEELS ?= 1
PY := $(VENV)/bin/python
export ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST

.PHONY: setup demo test test-fast lint format bench demo-bag docs-report clean

setup: $(VENV)/.installed

$(VENV)/.installed: requirements.txt requirements-ros.txt requirements-dev.txt setup.py
	python3 -m venv $(if $(filter 0,$(ROS_WHEELS)),--system-site-packages,) $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q $(if $(filter 0,$(ROS_WHEELS)),,-r requirements-ros.txt) -r requirements.txt -r requirements-dev.txt
	$(VENV)/bin/pip install -q --no-deps -e .
	touch $@

demo: setup
	$(VENV)/bin/tls-registration demo

# two workers: the tests that start ROS nodes on one, in order, the offline tests beside them (test/conftest.py)
test: setup lint
	$(PY) -m pytest -q --durations=25 -n 2 --dist loadgroup test

# without the tests marked slow (> 60 s each: whole graph runs with a node killed, test_rejoin's session)
test-fast: setup lint
	$(PY) -m pytest -q -n 2 --dist loadgroup -m "not slow" test

# ruff (ruff.toml): the linter and the formatter's check; `make format` rewrites the tree
lint: setup
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

format: setup
	$(VENV)/bin/ruff format .
	$(VENV)/bin/ruff check --fix .

bench: setup
	$(PY) bench/run_all.py

demo-bag: setup
	$(VENV)/bin/tls-registration simulate --scene two_rooms --seed 7 --points-per-scan 100000 --out bags/demo_two_rooms.mcap

clean:
	rm -rf out .pytest_cache

docs-report: setup
	$(VENV)/bin/tls-registration process bags/demo_two_rooms.mcap --out out/docs_report --quiet \
		--control-points bags/demo_two_rooms.control_points.csv
	cp out/docs_report/report.html docs/example_report.html
