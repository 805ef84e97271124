"""The service against the real ArduCopter SITL (issue 22): ArduPilot's own firmware, physics and EKF3.

Found through ``ARDUPILOT_SITL`` or ``<repo>/../shared/sitl/arducopter/`` (tests/sitl.py); skipped, with the
reason, where it is absent. One SITL serves the module, at ``--speedup 5`` (``$SITL_SPEEDUP`` to change it; the
service runs in real time on the vehicle's clock, 333 Hz of it): started in a fresh temporary folder, waited for
until its EKF uses GPS, ended by its PID. Every flight starts on the ground (one that ends in the air, handed over,
is landed by ArduCopter's LAND before the next) and is judged by the simulator's truth (SIM_STATE), not by what
the service saw. Beside ssnn-appc: px4-pos (our PX4-style position controller) and ArduCopter's own GUIDED position
controller flying the same reference (tests/sitl_yardstick.py): docs/results/sitl.md has the table.
"""

from __future__ import annotations

import time

import pytest

import sitl
import sitl_yardstick
from service_procs import Proc

FOUND = sitl.find_arducopter()
pytestmark = pytest.mark.skipif(bool(FOUND.why), reason=FOUND.why or "ArduCopter SITL present")

SPEEDUP = sitl.speedup(5.0)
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


def fly(v: sitl.Sitl, tmp_path, mission: str, output: str = "attitude", controller: str = "ssnn-appc"):
    run = tmp_path / "run"
    args = ["--udp", v.port, "--config", CONFIG, "--controller", controller, "--output", output, "--mission", mission,
            "--no-zenoh", "--out", run]
    t0 = time.monotonic()
    try:
        with Proc("offboard", args, tmp_path, "service", timeout_s=FLIGHT_TIMEOUT_S) as p:
            rc = p.wait()
    finally:
        assert v.alive(), f"the SITL died: {v.log_tail()}"
        landed_by_us = sitl_yardstick.settle_on_ground(v.kind, v.port)  # (the next flight starts on the ground)
    wall = time.monotonic() - t0
    print(f"\n{controller} {output} {mission}: {wall:.1f} s wall" + (" (landed after a hand-over)" if landed_by_us else ""))
    return rc, p.stderr, run, wall


def report(name: str, judged: dict) -> None:
    s = judged["summary"]
    print(f"{name}: outcome {s['outcome']}; true RMS {judged['rms_m']} (the service's {s['rms_position_m']}), worst "
          f"{judged['max_after_settle_m']:.3f} m; loop {s['loop_rate_hz']:.0f} Hz, realtime factor "
          f"{s['realtime_factor']:.2f}")


# the bounds, by the truth: what each flew here (docs/results/sitl.md: x1 0.076-0.082 m ssnn-appc, 0.125-0.166 m
# px4-pos; x5 0.115 m and 0.12-0.16 m) with about twice that as the margin
@pytest.mark.parametrize("controller, mission, rms_max_m", [
    ("ssnn-appc", "figure8", 0.25), ("px4-pos", "figure8", 0.3), ("ssnn-appc", "square", 0.25),
    ("px4-pos", "square", 0.4)])
def test_mission_from_the_ground_to_disarmed(vehicle, tmp_path, controller, mission, rms_max_m):
    """figure8 (two laps of 8 m x 4 m at 1.5 m/s) and the square of waypoints, attitude output, supervisor on:
    from the ground to landed and disarmed, tracked by the truth."""
    rc, err, run, wall = fly(vehicle, tmp_path, mission, controller=controller)
    assert rc == 0, err[-3000:]
    # the plumbing, in the service's own words: rates negotiated, EKF waited for, armed, LAND, disarmed
    for said in ("granted at", "vehicle ready after", "the vehicle streams ATTITUDE at", "armed and in GUIDED_NOGPS",
                 "requested LAND: result 0", "landed and disarmed"):
        assert said in err, f"{said!r} not in the service's messages:\n{err[-3000:]}"
    judged = sitl.judge_by_truth(run)
    report(f"{controller} {mission}", judged)
    assert 250.0 <= judged["summary"]["stream_rate_hz"] <= 400.0  # SCHED_LOOP_RATE 400: 333 Hz, not the 1 kHz asked
    assert judged["climb_m"] > 2.0  # the missions fly 2.5 m above the start
    assert judged["tracked"], judged
    assert judged["rms_m"]["10-30"] < rms_max_m
    assert abs(judged["end_height_m"]) < 0.3


def test_arducopter_own_position_controller(vehicle, tmp_path):
    """The yardstick: ArduCopter's own GUIDED position controller on the figure8 reference (position, velocity,
    acceleration), from its own take-off to LAND and the disarm; judged by the truth the same way."""
    s = sitl_yardstick.fly("arducopter", vehicle.port, "figure8", CONFIG, tmp_path / "run")
    judged = sitl.judge_by_truth(tmp_path / "run")
    print(f"ArduCopter GUIDED figure8: {s['wall_s']:.1f} s wall; true RMS {judged['rms_m']}, worst "
          f"{judged['max_after_settle_m']:.3f} m")
    assert judged["climb_m"] > 2.0 and abs(judged["end_height_m"]) < 0.3
    assert judged["tracked"], judged
    assert judged["rms_m"]["10-30"] < 0.25  # (measured 0.068 and 0.086 m at x1)


@pytest.mark.parametrize("controller", ["ssnn-appc", "px4-pos"])
def test_rates_output(vehicle, tmp_path, controller):
    """``rates`` (thrust + body rates through ArduCopter's rate input) beside ``attitude``: hover from the ground."""
    rc, err, run, wall = fly(vehicle, tmp_path, "hover", output="rates", controller=controller)
    judged = sitl.judge_by_truth(run)
    report(f"{controller} rates hover", judged)
    assert judged["climb_m"] > 1.0  # it took off on rates
    assert rc == 0 and "landed and disarmed" in err, err[-3000:]
    assert judged["tracked"], judged
    assert judged["rms_m"]["10-30"] < 0.25  # (measured 0.051 m ssnn-appc, 0.034 m px4-pos at x1)
