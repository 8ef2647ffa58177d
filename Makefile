# ftc: the two README commands are `make demo` and `make test`; both run `make setup` first.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PKGS := src/ftc_core src/ftc_ros src/ftc_sim src/ftc_controller src/ftc_supervisor src/ftc_compose
TOP_DEPS := ros-jazzy-rclpy ros-jazzy-common-interfaces ros-jazzy-rmw-fastrtps-cpp \
	pin numpy mcap mcap-ros2-support matplotlib pyyaml pytest dask distributed tqdm \
	example-robot-data foxglove-sdk websockets protobuf mujoco-core numba \
	colcon-core colcon-ros colcon-python-setup-py pytest-xdist
# every rclpy process stays on loopback; tests pick their own ROS_DOMAIN_ID
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export MPLBACKEND := Agg

.PHONY: setup demo test test-lab offline bench clean
setup: $(VENV)/.ftc-setup

$(VENV)/.ftc-setup: requirements.lock $(foreach p,$(PKGS),$(p)/setup.py)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -c requirements.lock $(TOP_DEPS)
	$(PY) -m pip install -q --disable-pip-version-check --no-deps $(foreach p,$(PKGS),-e $(p))
	@touch $@

demo: setup
	$(VENV)/bin/ftc_demo --params-file config/paper_puma600.yaml --out out/demo --record out/demo/run.mcap

offline: setup
	$(VENV)/bin/ftc_scenario --params-file config/paper_puma600.yaml --out out/paper

test: setup
	$(PY) -m pytest -q -n 2 --dist loadfile -m 'not realtime and not lab' tests
	$(PY) -m pytest -q -m 'realtime and not lab' tests

# realtime against plants ftc does not run itself: one written apart from ftc
# (tests/lab_plant.py) and the full paper run through ftc_sim as a ros2_control stack;
# not yet shown reliable enough for every run, so not part of make test
test-lab: setup
	$(PY) -m pytest -q -m lab tests

bench: setup
	$(PY) bench/offline.py

clean:
	rm -rf out ros2_ws/build ros2_ws/install ros2_ws/log
