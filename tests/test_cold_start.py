"""A first run with no kernel cache: every kernel of the flight, on both ends (the service's controller, plant and
latency predictor; the built-in vehicle's plant and rotor loop), is compiled before the vehicle is armed, so no
compile lands inside the flight and no timeout counts it. In lockstep, and in real time, where the latency predictor
runs too (its kernel, compiled at the first prediction, once stalled a real-time torque flight for some 2 s until
the vehicle crashed; it is now compiled beside the controller's).

Behaviour, not speed: the cache is read when the service says it armed and again when the flight has ended; not
one kernel was added or rewritten in between. How fast the loop ran under the machine's load is bench/'s concern."""

from __future__ import annotations

import csv
import json
import math
import os
import time

import pytest

from service_procs import Proc, free_port


def _cache(cache) -> dict[str, int]:
    return {str(p.relative_to(cache)): p.stat().st_mtime_ns for p in cache.rglob("*") if p.suffix in (".nbi", ".nbc")}


def _wait_for_line(svc: Proc, text: str, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end and svc.proc.poll() is None:
        if text in svc.stderr:
            return True
        time.sleep(0.01)
    return text in svc.stderr


# a bound, not a speed: past the service's own wait for the built-in vehicle's compile ([service]
# sim_start_timeout_s, 600 s) with the controller's compile beside it (x500_autopilot's took 365 s of a 2-core
# machine at load 11 here, then armed at 370 s; the first bound, 300 s, failed that run though the flight was good)
BOUND_S = 900.0
# (timing, the command's --config and --output): the paper's frame both ways, and the first hour's x500 through the
# autopilot's own loop in real time (simbridge's stock loop and rotor kernels, which once compiled past the
# service's HEARTBEAT wait)
CASES = {"lockstep": ("lockstep", [], "torque"), "real time": ("real time", [], "torque"),
         "x500_autopilot, real time": ("real time", ["--config", "configs/airframes/x500_autopilot.toml"], "attitude")}


@pytest.mark.parametrize("case", list(CASES))
def test_a_cold_cache_compiles_before_the_flight(tmp_path, case):
    timing, config, output = CASES[case]
    cache = tmp_path / "empty-kernel-cache"
    cache.mkdir()
    args = ["--sim", "--udp", free_port(), *config, "--output", output, "--duration", 3, "--out", tmp_path / "run",
            "--no-zenoh"] + (["--lockstep"] if timing == "lockstep" else [])
    env_before = os.environ.get("NUMBA_CACHE_DIR")
    os.environ["NUMBA_CACHE_DIR"] = str(cache)  # inherited by the service and the simbridge it starts
    try:
        with Proc("offboard", args, tmp_path, "service", timeout_s=BOUND_S + 60) as svc:
            armed = _wait_for_line(svc, "armed and in OFFBOARD", BOUND_S)
            at_arming = _cache(cache)
            landed = _wait_for_line(svc, "flight loop ended", 120)  # before the run folder is written
            after_flight = _cache(cache)
            code = svc.wait()
    finally:
        if env_before is None:
            os.environ.pop("NUMBA_CACHE_DIR", None)
        else:
            os.environ["NUMBA_CACHE_DIR"] = env_before
    err = svc.stderr
    assert code == 0 and armed and landed, err[-3000:]
    assert any(name.endswith(".nbi") for name in at_arming), "the kernels were compiled into the empty cache"
    assert after_flight == at_arming, f"compiled in flight: {sorted(set(after_flight.items()) - set(at_arming.items()))}"
    ready, armed_at = err.find("controller ssnn-appc ready in"), err.find("armed and in OFFBOARD")
    assert 0 <= ready < armed_at, "compiled before the vehicle was armed"
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    # flown to its end, the last step recorded within the last half second of the 3 s (x500_autopilot's 200 Hz
    # realistic estimate left its last recorded step at 2.875 s in one run here)
    assert s["ran_to_end"] and s["sim_s"] > 2.5
    assert "lost" not in err
    with open(tmp_path / "run" / "controller.csv") as f:
        t = [float(row["t_s"]) for row in csv.DictReader(f)]
    # on the vehicle's clock, one row in each 10 ms of it at most (the stated 100 Hz), up to where the flight ended
    # (how many rows a loaded machine's real-time loop gets there is bench/'s)
    bins = [math.floor(v * 100 + 1e-6) for v in t]
    assert t and t[-1] <= s["sim_s"] and all(a < b for a, b in zip(bins, bins[1:])), t[:20]
    if timing == "real time":
        assert s["latency"]["compensation"] == "predict" and s["latency"]["steps_predicted"] > 0
