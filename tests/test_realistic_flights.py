"""Over MAVLink on the realistic estimate (issue 19), judged on the true flight (simbridge --truth).

The airframe files stream a late, drifting, noisy estimate at 200 Hz with jitter; in lockstep each setpoint buys the
gap to the next estimate (about 5 ms), so a 54 s flight is ~11,000 exchanges, not 54,000. The run's own RMS is the
error against the estimate; these tests read simbridge's truth log (``offboard.report.truth``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from offboard.report.truth import true_flight
from service_procs import Proc, free_port

ROOT = Path(__file__).resolve().parents[1]


def _fly(tmp_path: Path, frame: str, output: str, controller: str = "ssnn-appc", extra=()) -> tuple[dict, dict]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    truth = tmp_path / "truth.csv"
    args = ["--sim", "--lockstep", "--udp", free_port(), "--config", ROOT / "configs" / "airframes" / frame,
            "--output", output, "--controller", controller, "--mission", "figure8", "--out", tmp_path / "run",
            "--no-zenoh", f"--sim-args=--truth {truth}", *extra]
    with Proc("offboard", args, tmp_path, "service", timeout_s=500) as svc:
        code = svc.wait()
    assert code == 0, svc.stderr[-3000:]
    return json.loads((tmp_path / "run" / "summary.json").read_text()), true_flight(tmp_path / "run", truth)


def test_x500_figure8_on_the_realistic_estimate_is_tracked_in_the_true_flight(tmp_path):
    s, true = _fly(tmp_path, "x500.toml", "torque")
    assert s["outcome"] == "tracked" and not s["nonfinite"] and s["envelope_violations"] == 0
    assert 50.0 < s["sim_s"] < 60.0
    # the estimate really was off (2 cm drift, 2 mm white) ...
    assert 0.01 < true["estimate_rms"] < 0.1
    # ... and the vehicle tracked anyway: as offline (0.03-0.06 m over seeds), well inside the 0.5 m tolerance and the 2 m loss
    assert true["outcome"] == "tracked" and true["max_after_settle"] < 0.3
    assert true["rms_10_30"] < 0.1 and true["rms_40_60"] < 0.1
    # one controller step per estimate: about 200 Hz of the vehicle's time, not 1 kHz (the steps flown are
    # loop_rate_hz x wall_s: the loop's own count over its own wall time)
    step_s = s["sim_s"] / (s["loop_rate_hz"] * s["wall_s"])
    assert 0.0045 < step_s < 0.0055, step_s
    # ... and controller.csv is at its stated 100 Hz of vehicle time all the same, not one row in 10 steps (20 Hz)
    t = np.loadtxt(tmp_path / "run" / "controller.csv", delimiter=",", skiprows=1, usecols=0)
    assert 0.0095 < float(np.median(np.diff(t))) < 0.0105


@pytest.mark.slow
def test_through_the_stock_px4_loop_the_autopilot_overlay_tracks_the_realistic_estimate(tmp_path):
    """attitude output through simbridge's stock PX4 loop with x500_autopilot.toml's 1.0 m floors (issue 20 is
    the one that narrows them): tracked on the true flight, at the accuracy the noiseless run has (0.12 / 0.40-0.49
    m in docs/results/stock-loops.md), not better. Since issue 20 the overlay keeps PX4's setpoint limits: at the t = 30 s jump the
    tilt limit bites and the supervisor re-opens an envelope once ("degraded", docs/results/stock-loops.md: 0.137 / 0.518 m on
    the true flight); x500_px4_attitude.toml is the overlay that narrows the floors."""
    s, true = _fly(tmp_path, "x500_autopilot.toml", "attitude")
    # issue 21: tracked only below 0.5 m; at this accuracy a run may be "degraded" (off the tolerance), never lost
    assert s["outcome"] in ("tracked", "degraded") and not s["nonfinite"]
    assert true["outcome"] in ("tracked", "degraded") and true["max_after_settle"] < 1.0


@pytest.mark.slow
def test_in_real_time_beside_two_cpu_bound_processes_figure8_tracks_as_in_lockstep(tmp_path):
    """Issue 19: figure8 on x500 with the realistic estimate, in real time, while two CPU-bound processes (started
    and ended here, by PID) compete for this machine's cores: tracked on the true flight (or degraded at the jump,
    as in lockstep, within 1 m), with no false alarm of the follow monitor. The service's default output
    (attitude) through simbridge's stock PX4 loop, with x500_autopilot.toml. The torque output does not pass this
    in real time (docs/results/estimate.md, "Real time").

    Its RMS against the same flight in lockstep is printed, not asserted. Real time is not repeatable: 10 such
    flights here (2026-12-24) measured 0.064-0.166 m RMS 40-60 s against lockstep's 0.070 m, and 3 of the 10 were
    past the issue's 1.5x (docs/results/estimate.md, "Real time"). That goal is not met."""
    import subprocess
    import sys

    _, lock = _fly(tmp_path / "lockstep", "x500_autopilot.toml", "attitude")
    hogs = [subprocess.Popen([sys.executable, "-c", "import time\nt = time.monotonic()\n"
                              "while time.monotonic() - t < 240: pass"]) for _ in range(2)]
    try:
        truth = tmp_path / "rt" / "truth.csv"
        (tmp_path / "rt").mkdir()
        args = ["--sim", "--udp", free_port(), "--config", ROOT / "configs" / "airframes" / "x500_autopilot.toml",
                "--output", "attitude", "--mission", "figure8", "--out", tmp_path / "rt" / "run", "--no-zenoh",
                f"--sim-args=--truth {truth}"]
        with Proc("offboard", args, tmp_path / "rt", "service", timeout_s=240) as svc:
            code = svc.wait()
        assert all(h.poll() is None for h in hogs), "the CPU-bound processes ran through the flight"
    finally:
        for h in hogs:
            h.kill()
            h.wait(timeout=10)
    assert code == 0, svc.stderr[-3000:]
    rt = true_flight(tmp_path / "rt" / "run", truth)
    print(f"\nreal time beside two CPU-bound processes: {rt}\nlockstep: {lock}")  # (pytest -s shows the figures)
    # the overlay's 1.0 m floors: within the 2 m loss bound, past the 0.5 m tolerance at the jump ("degraded") as
    # in lockstep
    assert rt["outcome"] in ("tracked", "degraded") and rt["max_after_settle"] < 1.0, (rt, svc.stderr[-2000:])
    summary = json.loads((tmp_path / "rt" / "run" / "summary.json").read_text())
    assert not summary["follow_monitor"]["events"], summary["follow_monitor"]  # (it once lost this flight)
    print("RMS real time / lockstep: " + ", ".join(f"{w} {rt[w] / lock[w]:.2f}x" for w in ("rms_10_30", "rms_40_60")))
