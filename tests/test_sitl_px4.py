"""The service against the real PX4 SITL with SIH (issue 22): PX4's own firmware, its SIH physics and EKF2.

Found through ``PX4_SITL`` or ``<repo>/../shared/sitl/px4/`` (tests/sitl.py); skipped, with the reason, where it is
absent. PX4 runs lockstep with SIH at ``PX4_SIM_SPEED_FACTOR`` 5 (measured 4.9x; 1 without ``bc``), in a fresh
PX4_WORKDIR, on the first instance whose ports are free; nothing is relaxed (no parameter is changed). Judged by
PX4's ground truth (HIL_STATE_QUATERNION), not by what the service saw.
"""

from __future__ import annotations

import time

import pytest

import sitl
from service_procs import Proc

FOUND = sitl.find_px4()
pytestmark = pytest.mark.skipif(bool(FOUND.why), reason=FOUND.why or "PX4 SITL present")

SPEEDUP = sitl.px4_speedup(5.0)  # (real time where bc, which PX4's start script needs for a factor, is missing)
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


def test_plumbing_offboard_takeoff_land_disarm(vehicle, tmp_path):
    """Ready, connected, armed, OFFBOARD, off the ground, AUTO/LAND and disarmed; tracked by the truth."""
    run = tmp_path / "run"
    args = ["--udp", vehicle.port, "--config", CONFIG, "--output", "attitude", "--mission", "hover", "--no-zenoh",
            "--out", run]
    t0 = time.monotonic()
    with Proc("offboard", args, tmp_path, "service", timeout_s=FLIGHT_TIMEOUT_S) as p:
        rc = p.wait()
    wall = time.monotonic() - t0
    err = p.stderr
    assert rc == 0, err[-3000:]
    for said in ("vehicle ready after", "the vehicle streams ATTITUDE at", "armed and in OFFBOARD",
                 "requested LAND: result 0", "landed and disarmed"):
        assert said in err, f"{said!r} not in the service's messages:\n{err[-3000:]}"
    judged = sitl.judge_by_truth(run)
    s = judged["summary"]
    print(f"hover: {wall:.1f} s wall; streams {s['stream_rate_hz']:.0f} Hz; RMS 10-30 s {judged['rms_m']['10-30']:.3f} m "
          f"true, {s['rms_position_m']['10-30']:.3f} m as the service saw it, its estimate {judged['estimate_rms_m']:.3f} m "
          f"off the truth; climbed {judged['climb_m']:.2f} m")
    assert judged["climb_m"] > 2.0
    assert abs(judged["end_height_m"]) < 0.3
    assert judged["tracked"] and s["outcome"] == "tracked"
    # the truth's error is about twice what the service sees: SIH's EKF2 (GPS only) is itself 0.1-0.4 m off the
    # truth (estimate_rms_m), and the controller tracks the estimate. Measured 0.19-0.76 m true (0.10-0.30 m as
    # seen) over six runs: the bound is the summary's own "lost" threshold, judged on the truth
    assert judged["rms_m"]["10-30"] < s["tracking_rule"]["lost_threshold_m"]
