"""The service against the real ArduCopter SITL (issue 22): ArduPilot's own firmware, physics and EKF3.

Found through ``ARDUPILOT_SITL`` or ``<repo>/../shared/sitl/arducopter/`` (tests/sitl.py); skipped, with the
reason, where it is absent. One SITL serves the module, at ``--speedup 5`` (measured 5.0x; the service runs in real
time on the vehicle's clock, 333 Hz of it): started in a fresh temporary folder, waited for until its EKF uses GPS,
ended by its PID. Every flight starts on the ground, the service's own way (``python -m offboard --udp PORT``), and
is judged by the simulator's truth (SIM_STATE), not by what the service saw.
"""

from __future__ import annotations

import time

import pytest

import sitl
from service_procs import Proc

FOUND = sitl.find_arducopter()
pytestmark = pytest.mark.skipif(bool(FOUND.why), reason=FOUND.why or "ArduCopter SITL present")

SPEEDUP = 5.0
CONFIG = "configs/airframes/ardupilot_quad_autopilot.toml"
READY_TIMEOUT_S = 120.0  # wall: boot to "EKF3 IMU0 is using GPS" is ~42 s of its time (8.3 s at 5x)
FLIGHT_TIMEOUT_S = 240.0  # wall, per service run (a cold kernel cache compiles the controller first: ~60 s)


@pytest.fixture(scope="module")
def vehicle():
    v = sitl.arducopter(FOUND, SPEEDUP)
    try:
        ready = sitl.start_ready(v, READY_TIMEOUT_S)
        print(f"\nArduCopter SITL x{SPEEDUP:g}: HEARTBEAT after {ready.heartbeat_s:.1f} s, EKF ready after "
              f"{ready.ready_s:.1f} s wall ({ready.ready_boot_s:.1f} s of its time), flags 0x{ready.flags:x}")
        yield v
    finally:
        v.stop()


def fly(v: sitl.Sitl, tmp_path, mission: str, output: str = "attitude", extra=()):
    run = tmp_path / "run"
    args = ["--udp", v.port, "--config", CONFIG, "--output", output, "--mission", mission, "--no-zenoh",
            "--out", run, *extra]
    t0 = time.monotonic()
    with Proc("offboard", args, tmp_path, "service", timeout_s=FLIGHT_TIMEOUT_S) as p:
        rc = p.wait()
    wall = time.monotonic() - t0
    assert v.alive(), f"the SITL died: {v.log_tail()}"
    return rc, p.stderr, run, wall


def test_plumbing_ekf_arm_takeoff_land_disarm(vehicle, tmp_path):
    """Ready, connected, armed, off the ground, landed by ArduCopter's LAND and disarmed: the whole plumbing."""
    rc, err, run, wall = fly(vehicle, tmp_path, "hover")
    assert rc == 0, err[-3000:]
    for said in ("granted at", "vehicle ready after", "the vehicle streams ATTITUDE at", "armed and in GUIDED_NOGPS",
                 "requested LAND: result 0", "landed and disarmed"):
        assert said in err, f"{said!r} not in the service's messages:\n{err[-3000:]}"
    judged = sitl.judge_by_truth(run)
    s = judged["summary"]
    print(f"hover: {wall:.1f} s wall; streams {s['stream_rate_hz']:.0f} Hz; RMS 10-30 s {judged['rms_m']['10-30']:.3f} m "
          f"true, {s['rms_position_m']['10-30']:.3f} m as the service saw it, its estimate {judged['estimate_rms_m']:.3f} m "
          f"off the truth; climbed {judged['climb_m']:.2f} m")
    assert 250.0 <= s["stream_rate_hz"] <= 400.0  # SCHED_LOOP_RATE 400: 333 Hz granted, not the 1 kHz asked
    assert judged["climb_m"] > 2.0  # the hover mission is 2.5 m above the start
    assert abs(judged["end_height_m"]) < 0.3  # and it ended on the ground (it disarmed: the service saw that)
    assert judged["tracked"] and s["outcome"] == "tracked"
    assert judged["rms_m"]["10-30"] < 0.25


def test_figure8_judged_by_the_truth(vehicle, tmp_path):
    """figure8 (take-off, two laps of 8 m x 4 m at 1.5 m/s, land) in attitude output: tracked by the truth."""
    rc, err, run, wall = fly(vehicle, tmp_path, "figure8")
    assert rc == 0, err[-3000:]
    judged = sitl.judge_by_truth(run)
    s = judged["summary"]
    print(f"figure8: {wall:.1f} s wall, realtime factor {s['realtime_factor']:.2f}; true RMS {judged['rms_m']} "
          f"(service's {s['rms_position_m']}), worst {judged['max_after_settle_m']:.3f} m; outcome {s['outcome']}")
    assert judged["tracked"], judged
    assert judged["rms_m"]["10-30"] < 0.25 and judged["rms_m"]["40-60"] < 0.25
    assert abs(judged["end_height_m"]) < 0.3
