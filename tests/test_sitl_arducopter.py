"""The service against the real ArduCopter SITL: ArduPilot's own firmware, physics and EKF3.

Found through ``ARDUPILOT_SITL`` or ``<repo>/../shared/sitl/arducopter/`` (tests/sitl.py); skipped, with the
reason, where it is absent. One SITL serves the module, at ``--speedup 5`` (``$SITL_SPEEDUP`` to change it; the
service runs in real time on the vehicle's clock, 333 Hz of it): started in a fresh temporary folder, waited for
until its EKF uses GPS, ended by its PID. Every flight starts on the ground (one that ends in the air, handed over,
is landed by ArduCopter's LAND before the next) and is judged by the simulator's truth (SIM_STATE), not by what
the service saw.

Three flights, one per thing CI must prove, each proving several (they take ~1 minute together at x5 on an idle
machine): ssnn-appc on figure8 through ``attitude``; px4-pos on the square of waypoints through ``rates``; and
ArduCopter's own GUIDED position controller on figure8 (tests/sitl_yardstick.py), the yardstick. Together: both
missions, both outputs, both of our controllers and the autopilot's own, each from the ground, supervisor on, to
landed and disarmed. The other combinations (px4-pos on figure8, ssnn-appc on the square and through ``rates``, the
yardstick on the square) are flown by bench/sitl_table.py: docs/results/sitl.md has that table, px4-pos beside
ssnn-appc beside ArduCopter's own. Where the machine starves the service's loop, tests/sitl_verdict.py decides
what a flight proves (flown again in real time, or skipped with the measured rate; never failed as if the
controller lost, never passed without a warning).
"""

from __future__ import annotations


import pytest

import sitl
import sitl_verdict
import sitl_yardstick

FOUND = sitl.find_arducopter()
pytestmark = pytest.mark.skipif(bool(FOUND.why), reason=FOUND.why or "ArduCopter SITL present")

SPEEDUP = sitl.speedup(5.0)
CONFIG = "configs/airframes/ardupilot_quad_autopilot.toml"
READY_TIMEOUT_S = 120.0  # wall: boot to "EKF3 IMU0 is using GPS" is ~42 s of its time (8.3 s at 5x)
FLIGHT_TIMEOUT_S = 240.0  # wall, per service run (a cold kernel cache compiles the controller first: ~60 s)
# what the service must have said on the way (its own words): rates negotiated, EKF waited for, armed, LAND, disarmed
PLUMBING = ("granted at", "vehicle ready after", "the vehicle streams ATTITUDE at", "armed and in GUIDED_NOGPS",
            "requested LAND: result 0", "landed and disarmed")


@pytest.fixture(scope="module")
def vehicle():
    yield from sitl_verdict.running(
        sitl_verdict.Vehicle(lambda s: sitl.arducopter(FOUND, s), SPEEDUP, READY_TIMEOUT_S, "ArduCopter SITL"))


def check_mission(f: dict, rms_max_m: float) -> None:
    """From the ground to landed and disarmed, tracked by the truth, the plumbing in the service's words."""
    judged, s = sitl_verdict.judged_mission(f, PLUMBING)
    print(f"{f['name']}: outcome {s['outcome']}; true RMS {judged['rms_m']} (the service's {s['rms_position_m']}), "
          f"worst {judged['max_after_settle_m']:.3f} m; loop {s['loop_rate_hz']:.0f} Hz, realtime factor "
          f"{s['realtime_factor']:.2f}")
    assert 250.0 <= s["stream_rate_hz"] <= 400.0  # SCHED_LOOP_RATE 400: 333 Hz, not the 1 kHz asked
    assert judged["climb_m"] > 2.0  # the missions fly 2.5 m above the start
    assert judged["tracked"], judged
    assert judged["rms_m"]["10-30"] < rms_max_m
    assert abs(judged["end_height_m"]) < 0.3


# the bounds, by the truth: what each flew here (docs/results/sitl.md: x1 0.076-0.082 m ssnn-appc figure8 and 0.15-0.17 m
# px4-pos on the square; x5 0.115 m ssnn-appc figure8) with about twice that as the margin
def test_ssnn_appc_figure8_attitude(vehicle, tmp_path):
    """Proves: ssnn-appc, the ``attitude`` output (the README's command), figure8 (two laps of 8 m x 4 m at 1.5 m/s),
    supervisor on, from the ground to landed and disarmed, tracked by the truth within 0.25 m RMS; and the plumbing
    the real firmware needs (rates refused and granted at 333 Hz, the EKF waited for, GUIDED_NOGPS, LAND, the
    disarm), in the service's own words."""
    flight = sitl_verdict.service_flight(CONFIG, ("figure8", "attitude", "ssnn-appc"), FLIGHT_TIMEOUT_S)
    sitl_verdict.fly_trusted(vehicle, flight, lambda f: check_mission(f, 0.25), tmp_path)


def test_px4_pos_square_rates(vehicle, tmp_path):
    """Proves: px4-pos, the ``rates`` output (thrust and body rates through ArduCopter's rate input), the waypoint
    mission (the square: four 4 m legs with 2 s hovers), supervisor on, from the ground to landed and disarmed,
    tracked by the truth within 0.4 m RMS; the same plumbing."""
    flight = sitl_verdict.service_flight(CONFIG, ("square", "rates", "px4-pos"), FLIGHT_TIMEOUT_S)
    sitl_verdict.fly_trusted(vehicle, flight, lambda f: check_mission(f, 0.4), tmp_path)


def check_own(f: dict) -> None:
    judged = sitl_yardstick.judged_landed(f, "ArduCopter GUIDED figure8")
    assert judged["tracked"], judged
    assert judged["rms_m"]["10-30"] < 0.25  # (measured 0.068 and 0.086 m at x1)


def test_arducopter_own_position_controller(vehicle, tmp_path):
    """Proves: the yardstick flies, ArduCopter's own GUIDED position controller on the figure8 reference (position,
    velocity, acceleration) from its own take-off to LAND and the disarm, judged by the truth the same way (within
    0.25 m RMS): what a user gets without us, on the same SITL and path as ssnn-appc's flight above."""
    sitl_verdict.fly_trusted(vehicle, lambda v, run: sitl_yardstick.fly_settled(v, CONFIG, run), check_own,
                             tmp_path)
