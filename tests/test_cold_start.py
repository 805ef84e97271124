"""A first run with no kernel cache: the controller and the plant are compiled before the vehicle is touched, so no
compile lands inside the flight and no timeout counts it (issue 11, cold start). In lockstep, and in real time, where
the latency predictor runs too: its kernel, compiled at the first prediction, stalled a real-time torque flight for
some 2 s until the vehicle crashed (found at c706ca5; now compiled beside the controller's)."""

from __future__ import annotations

import csv
import json
import os

import pytest

from service_procs import Proc, free_port


@pytest.mark.parametrize("timing", ["lockstep", "real time"])
def test_a_cold_cache_compiles_before_the_flight(tmp_path, timing):
    cache = tmp_path / "empty-kernel-cache"
    cache.mkdir()
    args = ["--sim", "--udp", free_port(), "--output", "torque", "--duration", 3, "--out", tmp_path / "run",
            "--no-zenoh"] + (["--lockstep"] if timing == "lockstep" else [])
    env_before = os.environ.get("NUMBA_CACHE_DIR")
    os.environ["NUMBA_CACHE_DIR"] = str(cache)  # inherited by the service and the simbridge it starts
    try:
        with Proc("offboard", args, tmp_path, "service", timeout_s=300) as svc:
            code = svc.wait()
    finally:
        if env_before is None:
            os.environ.pop("NUMBA_CACHE_DIR", None)
        else:
            os.environ["NUMBA_CACHE_DIR"] = env_before
    err = svc.stderr
    assert code == 0, err[-3000:]
    assert any(cache.rglob("*.nbi")), "the kernels were compiled into the empty cache"
    ready, armed = err.find("controller ssnn-appc ready in"), err.find("armed and in OFFBOARD")
    assert 0 <= ready < armed, "compiled before the vehicle was armed"
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["ran_to_end"] and s["sim_s"] > 2.9
    # a compile takes seconds; a flight step takes well under a millisecond: none of the steps paid for one
    assert s["step_time_us"]["max"] < 500_000, s["step_time_us"]
    assert "lost" not in err
    with open(tmp_path / "run" / "controller.csv") as f:
        t = [float(row["t_s"]) for row in csv.DictReader(f)]
    gaps = [b - a for a, b in zip(t, t[1:])]
    assert len(t) > 250 and max(gaps) < 0.5, f"the loop stalled {max(gaps):.2f} s (vehicle time) in flight"
    if timing == "real time":
        assert s["latency"]["compensation"] == "predict" and s["latency"]["steps_predicted"] > 1000
