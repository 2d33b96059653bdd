# Development tasks for wmr_formation_ros.
#
#   make venv   create .venv (only when requirements/setup files changed)
#   make test   run the test suite inside .venv (every tier)
#   make test-fast      the unit tier: no DDS, no rclpy context, no long offline fit
#                       (tests marked neither ros nor slow)
#   make test-dds       the deterministic DDS tier (ros, not realtime: lockstep, step by step)
#   make test-realtime  the real-time DDS tier (wall-clock nodes)
#   make demo   Scenario 1 over ROS 2 (lockstep) + the offline Table II reproduction
#   make clean  remove .venv, build artefacts and results

SHELL := /bin/bash
.SHELLFLAGS := -eu -o pipefail -c
.DEFAULT_GOAL := test

ROOT := $(patsubst %/,%,$(dir $(abspath $(lastword $(MAKEFILE_LIST)))))
VENV := $(ROOT)/.venv
PYTHON := $(VENV)/bin/python
STAMP := $(VENV)/.installed
# Interpreter used to create the venv (override: make PYTHON3=python3.11).
PYTHON3 ?= python3

# The venv is the ament prefix that holds rclpy, the rmw and the messages.
export AMENT_PREFIX_PATH := $(VENV)
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
# Default log dir for every recipe; `test` overrides it with a fresh temp dir.
export ROS_LOG_DIR ?= $(ROOT)/log/ros
# Deprecated in Jazzy and conflicting with ROS_AUTOMATIC_DISCOVERY_RANGE.
unexport ROS_LOCALHOST_ONLY

PYTEST_ARGS ?=

.PHONY: venv test test-fast test-dds test-realtime demo clean

venv: $(STAMP)

# --use-pep517 makes pip do a PEP 660 editable install, whose console scripts
# land in .venv/bin. Without it pip 23.2 falls back to `setup.py develop`,
# which honours setup.cfg's [develop] script_dir and would put them in
# .venv/lib/wmr_formation_ros/ instead (that layout is only for colcon/ros2 run).
# The stamp is newer than its inputs after a successful install, so a second
# `make test` does not touch the venv. COLCON_IGNORE keeps colcon from
# crawling the venv (it contains share/*/package.xml of the ROS wheels).
$(STAMP): requirements.txt setup.py setup.cfg package.xml
	@if [ ! -x "$(PYTHON)" ]; then \
	  echo "creating $(VENV)"; \
	  $(PYTHON3) -m venv "$(VENV)"; \
	fi
	touch "$(VENV)/COLCON_IGNORE"
	"$(PYTHON)" -m pip install -r "$(ROOT)/requirements.txt"
	"$(PYTHON)" -m pip install --use-pep517 --no-deps --no-build-isolation -e "$(ROOT)"
	"$(PYTHON)" -m wmr_formation_ros.core.warmup   # numba cache + the kernel extension (core/aot.py)
	"$(PYTHON)" -m compileall -q "$(ROOT)/wmr_formation_ros" >/dev/null   # .pyc even under PYTHONDONTWRITEBYTECODE
	touch "$@"

test: venv
	tmp="$$(mktemp -d)"; trap 'rm -rf "$$tmp"' EXIT; \
	ROS_LOG_DIR="$$tmp/ros_log" "$(PYTHON)" -m pytest -q test $(PYTEST_ARGS)

test-fast: venv
	"$(PYTHON)" -m pytest -q -m "not ros and not slow" test $(PYTEST_ARGS)

test-dds: venv
	tmp="$$(mktemp -d)"; trap 'rm -rf "$$tmp"' EXIT; \
	ROS_LOG_DIR="$$tmp/ros_log" "$(PYTHON)" -m pytest -q -m "ros and not realtime" test $(PYTEST_ARGS)

test-realtime: venv
	tmp="$$(mktemp -d)"; trap 'rm -rf "$$tmp"' EXIT; \
	ROS_LOG_DIR="$$tmp/ros_log" "$(PYTHON)" -m pytest -q -m realtime test $(PYTEST_ARGS)

# The main job: Scenario 1 over ROS 2 (simulator, leader, 4 followers as separate
# processes, lockstep) at full length with its figure and Table II-style summary,
# then the offline reproduction of Table II (3 scenarios x 2 controllers x 2 configs).
demo: venv
	"$(VENV)/bin/wmr-formation" run 1 --lockstep --output results/demo
	"$(VENV)/bin/wmr-formation" reproduce --output results/reproduce

clean:
	rm -rf "$(VENV)" build install log results .pytest_cache *.egg-info
	find . -path ./.git -prune -o -name __pycache__ -type d -prune -exec rm -rf {} +
