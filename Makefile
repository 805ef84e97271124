# Every target sets up .venv itself (python3 >= 3.11 on PATH is all a fresh machine needs).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test soak bench simulate report compare sweep clean

$(BIN)/python:
	$(PY) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# the main job: the paper scenario flown over MAVLink by the service against the built-in sim, in lockstep
demo: $(STAMP)
	$(BIN)/python -m offboard --sim --lockstep --output torque --out runs/demo
	$(BIN)/python -m offboard report runs/demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

# issue 10's soak: 10^6 fuzzed inputs against a simbridge process and against a flying service (minutes;
# docs/results/link-faults.md); SOAK_INPUTS=N for fewer. Niced: it shares the machine
soak: $(STAMP)
	nice -n 10 $(BIN)/python tests/soak.py

# make bench: every figure of docs/results/speed.md (about 12 min); make bench QUICK=1: a short pass of each (about 3 min)
bench: $(STAMP)
	$(BIN)/python bench/bench_step.py $(if $(QUICK),--duration 10 --repeats 1)
	$(BIN)/python bench/bench_loop.py $(if $(QUICK),--quick)
	$(BIN)/python bench/bench_start.py $(if $(QUICK),--quick)
	$(BIN)/python bench/bench_realtime.py $(if $(QUICK),--quick)
	$(BIN)/python bench/bench_scale.py $(if $(QUICK),--quick)
	$(BIN)/python bench/bench_rate.py $(if $(QUICK),--quick)
	$(BIN)/python bench/bench_lockstep_hover.py $(if $(QUICK),--quick)
	$(BIN)/python bench/stream_rates.py $(if $(QUICK),--quick)

simulate: $(STAMP)
	$(BIN)/python -m offboard simulate --config configs/paper.toml --out runs/ssnn-appc
	$(BIN)/python -m offboard report runs/ssnn-appc

compare: $(STAMP)
	$(BIN)/python -m offboard compare --config configs/paper.toml --out runs/compare

# the robustness study (issue 12): 144 offline runs on the local cores; rerun to resume after an interruption
sweep: $(STAMP)
	nice -n 10 $(BIN)/python -m offboard sweep configs/sweeps/robustness.toml --workers 2

clean:
	rm -rf $(VENV) runs .pytest_cache
