# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
PKGS := mpmpc_common mpmpc_ship_sim mpmpc_predictor mpmpc_plant mpmpc_controller mpmpc_bringup
STAMP := $(VENV)/.installed

export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
export RMW_IMPLEMENTATION := rmw_fastrtps_cpp

.PHONY: venv demo test bench clean

venv: $(STAMP)

$(STAMP): requirements.txt $(foreach p,$(PKGS),ros2_ws/src/$(p)/setup.py)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -r requirements.txt
	$(PY) -m pip install --quiet --no-deps $(foreach p,$(PKGS),-e ros2_ws/src/$(p))
	touch $@

demo: venv
	$(VENV)/bin/mpmpc-sim --controller both --duration 200 --seed 0

test: venv
	$(PY) -m pytest -q tests

bench: venv
	$(PY) tests/benchmarks/bench_offline.py
	$(PY) tests/benchmarks/bench_graph.py

clean:
	rm -rf $(VENV) build install log
