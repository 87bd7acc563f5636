# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
PKGS := mpmpc_common mpmpc_ship_sim mpmpc_predictor mpmpc_plant mpmpc_controller mpmpc_bringup
STAMP := $(VENV)/.installed
INSTALL_LOG := $(VENV)/install.log

export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
export RMW_IMPLEMENTATION := rmw_fastrtps_cpp

.PHONY: venv demo test bench bench-record soak clean

venv: $(STAMP)

$(STAMP): requirements.txt $(foreach p,$(PKGS),ros2_ws/src/$(p)/setup.py)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@echo "installing the dependencies and our packages into $(VENV) (log: $(INSTALL_LOG))"
	@( $(PY) -m pip install --upgrade pip && $(PY) -m pip install -r requirements.txt \
	   && $(PY) -m pip install --no-deps $(foreach p,$(PKGS),-e ros2_ws/src/$(p)) ) > $(INSTALL_LOG) 2>&1 \
	   || { tail -n 30 $(INSTALL_LOG); echo "make venv failed: see $(INSTALL_LOG)"; exit 1; }
	@touch $@

# The lockstep graph, both controllers on the default sea, on the hydraulic plant and on the linear
# reference, each recorded to MCAP; the report of all four; the identification of the hydraulic HDU.
LINEAR_REFERENCE := ros2_ws/src/mpmpc_common/mpmpc_common/config/linear_reference.yaml
demo: venv
	@mkdir -p out/report
	@echo "== the graph on the hydraulic plant (lockstep, both controllers, 200 s)"
	@ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(VENV)/bin/mpmpc-launch --in-process --clock lockstep \
		--controller both --duration 200 --seed 0 --record out/hydraulic.mcap --json out/launch_hydraulic.json
	@echo "== the graph on the linear reference plant"
	@ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(VENV)/bin/mpmpc-launch --in-process --clock lockstep \
		--controller both --duration 200 --seed 0 --params $(LINEAR_REFERENCE) --record out/linear.mcap \
		--json out/launch_linear.json
	@echo "== the report of the four recordings"
	@$(VENV)/bin/mpmpc-report out/hydraulic_mpc.mcap out/hydraulic_mpmpc.mcap out/linear_mpc.mcap \
		out/linear_mpmpc.mcap --out out/report
	@echo "== the identification of the hydraulic HDU"
	@$(VENV)/bin/mpmpc-identify --json out/report/identification.json --plot out/report/fig10_identification.png
	@echo "recordings: out/{hydraulic,linear}_{mpc,mpmpc}.mcap (open them in Foxglove or ros2 bag)"
	@echo "report:     out/report/report.md (TABLE 6 of both plants), out/report/hydraulic_mpc/ and linear_mpc/"
	@echo "            (metrics.json, report.md, figures), out/report/fig10_identification.png"

test: venv
	$(PY) -m pytest -q tests

bench: venv
	$(PY) tests/benchmarks/bench_offline.py
	$(PY) tests/benchmarks/bench_predictor.py
	$(PY) tests/benchmarks/bench_graph.py
	$(PY) tests/benchmarks/bench_sweep.py
	$(PY) tests/benchmarks/bench_help.py

# Ten minutes of the real-time graph recorded: messages published vs recorded, and RSS growth.
bench-record: venv
	$(PY) tests/benchmarks/bench_record.py --duration 600

# Long runs: mpmpc-sim --duration 3600 (peak RSS, growth after the first minute), then bench-record.
soak: venv
	$(PY) tests/benchmarks/bench_soak.py --durations 3600
	$(PY) tests/benchmarks/bench_record.py --duration 600

clean:
	rm -rf $(VENV) build install log
