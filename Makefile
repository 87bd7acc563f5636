# Two commands do all set-up on a fresh machine: `make demo` and `make test`.
# Python: the user's python3 when it is a supported version (a lock file exists for it), else the newest
# supported python3.X on the PATH; `make PYTHON=/path/to/python3.12 ...` chooses one.
SUPPORTED_PYTHONS := 3.13 3.12 3.11
PY_VERSION_OF = $(shell $(1) -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null)
PYTHON ?= $(firstword $(foreach p,python3 $(addprefix python,$(SUPPORTED_PYTHONS)),\
	$(if $(filter $(SUPPORTED_PYTHONS),$(call PY_VERSION_OF,$(p))),$(p))) python3)
VENV ?= .venv
PY := $(VENV)/bin/python
# The venv's own version once it exists, so that `make venv` keeps installing the lock it was made from.
PY_VERSION := $(if $(wildcard $(PY)),$(call PY_VERSION_OF,$(PY)),$(call PY_VERSION_OF,$(PYTHON)))
LOCK := requirements-py$(or $(PY_VERSION),-none).lock
PKGS := mpmpc_common mpmpc_ship_sim mpmpc_predictor mpmpc_plant mpmpc_controller mpmpc_analysis mpmpc_recording mpmpc_bringup
STAMP := $(VENV)/.installed
INSTALL_LOG := $(VENV)/install.log
TESTS ?= tests

export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
export RMW_IMPLEMENTATION := rmw_fastrtps_cpp

.PHONY: venv lock lint demo test test-quick test-py312 bench bench-record soak clean

venv: $(STAMP)

# Exactly the lock: every package at its pinned version and nothing unpinned (--no-deps everywhere, then
# pip check proves the lock closed); our packages editable, built with the locked setuptools.
$(STAMP): $(LOCK) $(foreach p,$(PKGS),ros2_ws/src/$(p)/setup.py)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	@echo "installing $(LOCK) and our packages into $(VENV) (log: $(INSTALL_LOG))"
	@( $(PY) -m pip install --no-deps $$(grep -E '^(pip|setuptools|wheel)==' $(LOCK)) \
	   && $(PY) -m pip install --no-deps -r $(LOCK) \
	   && $(PY) -m pip install --no-deps --no-build-isolation $(foreach p,$(PKGS),-e ros2_ws/src/$(p)) \
	   && $(PY) -m pip check ) > $(INSTALL_LOG) 2>&1 \
	   || { tail -n 30 $(INSTALL_LOG); echo "make venv failed: see $(INSTALL_LOG)"; exit 1; }
	@touch $@

requirements-py%.lock:
	@echo "make: $(if $(PY_VERSION),Python $(PY_VERSION) ($(PYTHON)) is not supported (no $@),$(PYTHON) does not run):" \
	     "use Python $(SUPPORTED_PYTHONS): make PYTHON=/path/to/python3.12 $(MAKECMDGOALS)" \
	     "(\`make clean\` first where .venv is of another version)"; exit 2

# Re-resolves every lock from requirements.txt, each under its own Python (pip-compile resolves for the
# interpreter it runs on): pins stay unless requirements.txt needs otherwise; UPGRADE=1 moves every pin to
# the newest release, UPGRADE_PACKAGE=numpy one package. LOCK_PYTHONS chooses which locks.
LOCK_PYTHONS ?= $(SUPPORTED_PYTHONS)
LOCK_TOOLS := .lock-tools
lock: $(addprefix lock-py,$(LOCK_PYTHONS))
lock-py%:
	@python=$(or $(PYTHON_$(subst .,,$*)),python$*); lock=requirements-py$*.lock; tools=$(LOCK_TOOLS)/py$*; \
	 test "$$($$python -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null)" = $* \
	   || { echo "make lock: $$python is not Python $* (make lock PYTHON_$(subst .,,$*)=/path/to/python$*)"; exit 2; }; \
	 echo "== $$lock ($$python)"; \
	 test -x $$tools/bin/pip-compile || { $$python -m venv $$tools \
	   && $$tools/bin/python -m pip install -q $$(test -f $$lock && echo -c $$lock) pip pip-tools; } || exit 1; \
	 $$tools/bin/pip-compile --quiet --no-header --strip-extras --allow-unsafe --no-emit-index-url \
	   --no-emit-find-links $(if $(UPGRADE),--upgrade) $(if $(UPGRADE_PACKAGE),--upgrade-package $(UPGRADE_PACKAGE)) \
	   -o $$lock requirements.txt

# The lockstep graph, both controllers on the default sea, on the hydraulic plant and on the linear
# reference, each recorded to MCAP; the report of all four; the identification of the hydraulic HDU.
LINEAR_REFERENCE := ros2_ws/src/mpmpc_common/mpmpc_common/config/linear_reference.yaml
# The traditional-MPC baseline leaves the operability limits on the default sea (max leg error 5.4 mm >
# 2 mm), so a launch of both controllers ends degraded:operability, exit 3 (docs/graph.md, "Status"): the
# demo takes exactly that, and nothing else short of ok.
ONLY_MPC_INOPERABLE = $(PY) -c 'import json, sys; d = json.load(open(sys.argv[1])); r = d["status_reasons"]; \
	sys.exit(0 if d["status"] == "ok" or d["status"] == "degraded:operability" and all(x.startswith("mpc: ") for x in r) \
	else sys.argv[1] + ": status " + d["status"])'
demo: venv
	@mkdir -p out/report
	@echo "== the graph on the hydraulic plant (lockstep, both controllers, 200 s)"
	@ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(VENV)/bin/mpmpc-launch --in-process --clock lockstep \
		--controller both --duration 200 --seed 0 --record out/hydraulic.mcap --json out/launch_hydraulic.json \
		|| $(ONLY_MPC_INOPERABLE) out/launch_hydraulic.json
	@echo "== the graph on the linear reference plant"
	@ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST $(VENV)/bin/mpmpc-launch --in-process --clock lockstep \
		--controller both --duration 200 --seed 0 --params $(LINEAR_REFERENCE) --record out/linear.mcap \
		--json out/launch_linear.json || $(ONLY_MPC_INOPERABLE) out/launch_linear.json
	@echo "== the report of the four recordings"
	@$(VENV)/bin/mpmpc-report out/hydraulic_mpc.mcap out/hydraulic_mpmpc.mcap out/linear_mpc.mcap \
		out/linear_mpmpc.mcap --out out/report
	@echo "== the identification of the hydraulic HDU"
	@$(VENV)/bin/mpmpc-identify --json out/report/identification.json --plot out/report/fig10_identification.png
	@echo "recordings: out/{hydraulic,linear}_{mpc,mpmpc}.mcap (open them in Foxglove or ros2 bag)"
	@echo "report:     out/report/report.md (TABLE 6 of both plants), out/report/hydraulic_mpc/ and linear_mpc/"
	@echo "            (metrics.json, report.md, figures), out/report/fig10_identification.png"

lint: venv
	$(VENV)/bin/ruff check .

test: venv lint
	$(PY) -m pytest -q $(TESTS)

# The quick subset: no ROS graph, nothing slow (markers in tests/conftest.py); goal < 90 s on 2 cores.
test-quick: venv lint
	$(PY) -m pytest -q -m "not graph and not slow" $(TESTS)

# The suite on a second Python in a venv of its own (CI: .ci/run runs a fast part of it).
PYTHON_312 ?= python3.12
test-py312:
	@$(PYTHON_312) -c 'import sys; assert sys.version_info[:2] == (3, 12)' 2> /dev/null || { echo \
	  "make test-py312: $(PYTHON_312) is not Python 3.12 (make test-py312 PYTHON_312=/path/to/python3.12)"; exit 2; }
	@$(MAKE) --no-print-directory test VENV=.venv-py3.12 PYTHON=$(PYTHON_312) TESTS="$(TESTS)"

bench: venv
	$(PY) tests/benchmarks/bench_offline.py
	$(PY) tests/benchmarks/bench_plant_integrator.py
	$(PY) tests/benchmarks/bench_predictor.py
	$(PY) tests/benchmarks/bench_forecast_reuse.py
	$(PY) tests/benchmarks/bench_graph.py
	$(PY) tests/benchmarks/bench_stall.py --stall-at 30
	$(PY) tests/benchmarks/bench_protocol_floor.py
	$(PY) tests/benchmarks/bench_callbacks.py --cpu
	$(PY) tests/benchmarks/bench_sweep.py
	$(PY) tests/benchmarks/bench_help.py
	$(PY) tests/benchmarks/bench_bad_input.py
	$(PY) tests/benchmarks/bench_command_auth.py

# Ten minutes of the real-time graph recorded: messages published vs recorded, and RSS growth.
bench-record: venv
	$(PY) tests/benchmarks/bench_record.py --duration 600

# Long runs: mpmpc-sim --duration 3600 (peak RSS, growth after the first minute), then bench-record in one
# process and in five (the launcher's and each node's RSS).
soak: venv
	$(PY) tests/benchmarks/bench_soak.py --durations 3600
	$(PY) tests/benchmarks/bench_record.py --duration 600
	$(PY) tests/benchmarks/bench_record.py --duration 600 --processes 5

clean:
	rm -rf $(VENV) .venv-py3.12 $(LOCK_TOOLS) build install log
