"""The service against the real PX4 SITL with SIH (issue 22): PX4's own firmware, its SIH physics and EKF2.

Found through ``PX4_SITL`` or ``<repo>/../shared/sitl/px4/`` (tests/sitl.py); skipped, with the reason, where it is
absent. PX4 runs lockstep with SIH at ``PX4_SIM_SPEED_FACTOR`` 5 (measured 4.9x; 1 without ``bc``), in a fresh
PX4_WORKDIR, on the first instance whose ports are free; nothing is relaxed (no parameter is changed). Judged by
PX4's ground truth (HIL_STATE_QUATERNION), not by what the service saw. Beside ssnn-appc: px4-pos and PX4's own
position controller (OFFBOARD position setpoints, tests/sitl_yardstick.py) on the same reference; every flight from
the ground to landed and disarmed (one handed over is landed by AUTO.LAND before the next). docs/results/sitl.md
has the table.
"""

from __future__ import annotations


import pytest

import sitl
import sitl_yardstick
from service_procs import Proc

FOUND = sitl.find_px4()
pytestmark = pytest.mark.skipif(bool(FOUND.why), reason=FOUND.why or "PX4 SITL present")

SPEEDUP = sitl.px4_speedup(sitl.speedup(5.0))  # (real time where bc, which PX4's start script needs for a factor, is missing)
CONFIG = "configs/airframes/sih_autopilot.toml"
FLIGHT_TIMEOUT_S = 240.0  # wall (a cold kernel cache compiles the controller first: ~60 s)


@pytest.fixture(scope="module")
def vehicle():
    v = sitl.px4(FOUND, SPEEDUP)
    try:
        ready = sitl.start_ready(v, 60.0)
        print(f"\nPX4 SIH x{SPEEDUP:g} (instance {v.instance}): HEARTBEAT after {ready.heartbeat_s:.1f} s, estimator "
              f"ready after {ready.ready_s:.1f} s wall ({ready.ready_boot_s:.1f} s of its time), flags 0x{ready.flags:x}")
        yield v
    finally:
        v.stop()


def fly(v: sitl.Sitl, tmp_path, mission: str, output: str = "attitude", controller: str = "ssnn-appc"):
    run = tmp_path / "run"
    args = ["--udp", v.port, "--config", CONFIG, "--controller", controller, "--output", output, "--mission", mission,
            "--no-zenoh", "--out", run]
    try:
        with Proc("offboard", args, tmp_path, "service", timeout_s=FLIGHT_TIMEOUT_S) as p:
            rc = p.wait()
    finally:
        assert v.alive(), f"the SITL died: {v.log_tail()}"
        sitl_yardstick.settle_on_ground(v.kind, v.port)  # (the next flight starts on the ground)
    judged = sitl.judge_by_truth(run)
    s = judged["summary"]
    print(f"\n{controller} {output} {mission}: outcome {s['outcome']}; true RMS {judged['rms_m']} (the service's "
          f"{s['rms_position_m']}), worst {judged['max_after_settle_m']:.3f} m; estimate {judged['estimate_rms_m']:.3f} m "
          f"off the truth")
    return rc, p.stderr, judged


# the bounds: the summary's own lost threshold (1 m), judged on the truth; SIH's EKF2 is itself 0.1-0.4 m off it
@pytest.mark.parametrize("controller, mission", [("ssnn-appc", "figure8"), ("px4-pos", "figure8"),
                                                 ("ssnn-appc", "square"), ("px4-pos", "square")])
def test_mission_from_the_ground_to_disarmed(vehicle, tmp_path, controller, mission):
    """figure8 and the square of waypoints, attitude output, supervisor on: landed and disarmed, tracked by the truth."""
    rc, err, judged = fly(vehicle, tmp_path, mission, controller=controller)
    assert rc == 0, err[-3000:]
    for said in ("vehicle ready after", "the vehicle streams ATTITUDE at", "armed and in OFFBOARD",
                 "requested LAND: result 0", "landed and disarmed"):
        assert said in err, f"{said!r} not in the service's messages:\n{err[-3000:]}"
    assert judged["climb_m"] > 2.0
    assert judged["tracked"], judged
    assert judged["rms_m"]["10-30"] < judged["summary"]["tracking_rule"]["lost_threshold_m"]
    assert abs(judged["end_height_m"]) < 0.3


def test_px4_own_position_controller(vehicle, tmp_path):
    """The yardstick: PX4's own position controller in OFFBOARD on the figure8 reference, from the ground to AUTO.LAND
    and the disarm; judged by the truth the same way."""
    s = sitl_yardstick.fly("px4", vehicle.port, "figure8", CONFIG, tmp_path / "run")
    judged = sitl.judge_by_truth(tmp_path / "run")
    print(f"PX4 OFFBOARD position figure8: {s['wall_s']:.1f} s wall; true RMS {judged['rms_m']}, worst "
          f"{judged['max_after_settle_m']:.3f} m")
    assert judged["climb_m"] > 2.0 and abs(judged["end_height_m"]) < 0.3
    assert judged["tracked"], judged


@pytest.mark.parametrize("controller", ["ssnn-appc", "px4-pos"])
def test_rates_output(vehicle, tmp_path, controller):
    """``rates`` (thrust + body rates through PX4's rate controller) beside ``attitude``: hover from the ground."""
    rc, err, judged = fly(vehicle, tmp_path, "hover", output="rates", controller=controller)
    assert judged["climb_m"] > 1.0
    assert rc == 0 and "landed and disarmed" in err, err[-3000:]
    assert judged["tracked"], judged
