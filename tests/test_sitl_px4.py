"""The service against the real PX4 SITL with SIH: PX4's own firmware, its SIH physics and EKF2, on a
motion-capture pose.

Found through ``PX4_SITL`` or ``<repo>/../shared/sitl/px4/`` (tests/sitl.py); skipped, with the reason, where it is
absent. PX4 runs lockstep with SIH at ``PX4_SIM_SPEED_FACTOR`` 5 (measured 4.9x; 1 without ``bc``), in a fresh
PX4_WORKDIR, on the first instance whose ports are free. Judged by PX4's ground truth (HIL_STATE_QUATERNION), not
by what the service saw; every flight from the ground to landed and disarmed (one handed over is landed by
AUTO.LAND before the next).

Why motion capture (tests/sitl_mocap.py): on SIH's simulated GPS, EKF2 is 0.25-0.4 m RMS off the truth in
figure8 whatever flies, because that GPS reports eph 0.9 m and 0.4 m/s for a noise of 0.14-0.2 m and 0.06-0.16
m/s and EKF2 weights it by the larger figures (docs/results/sitl.md, "Is the truth right?"), so no bound tighter
than the 2 m lost threshold held there for any controller. Here EKF2 fuses SIH's truth with 5 mm of noise, as an
indoor lab's camera system gives it, with GPS, the barometer, the range finder and the magnetometer off and the
vision noise floors and delay set (tests/sitl_mocap.py PARAMS: the only parameters changed, at boot; no check is
relaxed). Then the truth is what the vehicle flew on to a few centimetres, and the
bound is the mission's own: ``tracked`` (the summary's tracking_rule, 0.5 m) after 10 s, on the truth, for
ssnn-appc (px4-pos, PX4's stock position law, within 1 m: its lag is PX4's). Without a
global position PX4 arms a multirotor only outside its hold (AUTO/LOITER needs one), so the service enters OFFBOARD
first, and says so: that is among the plumbing checked. The GPS path, as a user gets SIH out of the box, is flown by
tests/test_sitl_px4_faults.py (its hold, refusal and failsafe) and by bench/sitl_table.py without ``--mocap``.

Three flights, one per thing CI must prove, each proving several (~1 minute together at x5 on an idle machine):
ssnn-appc on figure8 through ``attitude``; px4-pos on the hover mission through ``rates``; PX4's own position
controller (OFFBOARD position setpoints, tests/sitl_yardstick.py) on figure8, the yardstick. The other combinations
are flown by bench/sitl_table.py (docs/results/sitl.md, px4-pos beside ssnn-appc beside PX4's own).

Why ``rates`` flies the hover here and the square on ArduCopter: SIH drags the vehicle by SIH_KDV 1 N per m/s on
its 1 kg (1.8 m/s^2 at the square's 1.8 m/s), which PX4's position controller, and so px4-pos, meets only through
its slow velocity integral (MPC_XY_VEL_I_ACC 0.4): px4-pos lags 0.76-1.10 m behind the square as it sees it (3
flights, idle machine), which tests where its lag ends, not the plumbing. The waypoint mission's service code is
the same on both autopilots, and CI flies it on ArduCopter. Where the machine starves the service's loop,
tests/sitl_verdict.py decides what a flight proves (flown again in real time, or skipped with the measured rate;
never failed as if the controller lost, never passed without a warning). SIH is lockstep: starved, its own clock
slows with the service's loop, so it starves less often than ArduCopter.
"""

from __future__ import annotations

import pytest

import sitl
import sitl_truth
import sitl_verdict
import sitl_yardstick

FOUND = sitl.find_px4()
pytestmark = pytest.mark.skipif(bool(FOUND.why), reason=FOUND.why or "PX4 SITL present")

SPEEDUP = sitl.px4_speedup(sitl.speedup(5.0))  # (real time where bc, which PX4's start script needs for a factor, is missing)
CONFIG = "configs/airframes/sih_autopilot.toml"
FLIGHT_TIMEOUT_S = 240.0  # wall (a cold kernel cache compiles the controller first: ~60 s)
PLUMBING = ("vehicle ready after", "the vehicle streams ATTITUDE at", "no global position", "OFFBOARD first",
            "armed and in OFFBOARD", "requested LAND: result 0", "landed and disarmed")
YARDSTICK_MAX_M = 1.0  # px4-pos's worst error on the truth after 10 s (check_mission says why)
ESTIMATE_OFF_M = 0.1  # EKF2 on the pose against the truth, beyond offset and lag (measured 0.048-0.059 m RMS)


@pytest.fixture(scope="module")
def vehicle():
    yield from sitl_verdict.running(
        sitl_verdict.Vehicle(lambda s: sitl.px4(FOUND, s, mocap=True), SPEEDUP, 60.0, "PX4 SIH, motion capture"))


def check_mission(f: dict) -> None:
    """From the ground to landed and disarmed, tracked by the truth, the plumbing in the service's words."""
    judged, s = sitl_verdict.judged_mission(f, PLUMBING)
    print(f"\n{f['name']}: outcome {s['outcome']}; true RMS {judged['rms_m']} (the service's {s['rms_position_m']}), "
          f"worst {judged['max_after_settle_m']:.3f} m; estimate {judged['estimate_rms_m']:.3f} m off the truth; "
          f"(fit {judged['estimate_fit']}); loop {s['loop_rate_hz']:.0f} Hz, realtime factor {s['realtime_factor']:.2f}")
    # the judge's own footing: the rows are on the vehicle's clock (their estimate is the tlog's LOCAL_POSITION_NED
    # at their time; measured -5 ms, the state's age), else the truth would be taken at the wrong moments
    assert abs(judged["rows_lag_s"]) <= sitl_truth.ROW_LAG_TOLERANCE_S, judged["rows_lag_s"]
    # the footing of a tight bound: EKF2 flew on a pose within centimetres of the truth
    assert (judged["estimate_fit"] or {}).get("rms_m", float("inf")) < ESTIMATE_OFF_M, judged["estimate_fit"]
    assert judged["climb_m"] > 2.0
    # ssnn-appc: tracked by the truth, by the mission's own rule (its tolerance after settle_s), not only "not lost".
    # px4-pos is PX4's stock position law, whose lag is PX4's (on figure8 0.45-0.55 m RMS, as PX4's own): its hover's
    # worst was 0.24-0.45 m in four runs, so it is held to YARDSTICK_MAX_M, a bound a wandering flight breaks
    bound = s["tracking_rule"]["tracked_max_error_m"] if s.get("controller") == "ssnn-appc" else YARDSTICK_MAX_M
    assert judged["max_after_settle_m"] < bound, judged
    # ended at rest on the ground. Not at the height it started from: SIH's resting height moves from landing to
    # landing (measured 0.004-0.198 m below the boot position in one session, and from -0.66 to +0.68 m against
    # the flight's own start over a 10-flight table), so "on the ground" is the truth at rest after the disarm
    assert judged["end_speed_m_s"] < sitl_yardstick.END_SPEED_M_S, judged


def test_ssnn_appc_figure8_attitude(vehicle, tmp_path):
    """Proves: ssnn-appc, the ``attitude`` output, figure8, supervisor on, from the ground to landed and disarmed
    in OFFBOARD, tracked by the truth; the plumbing (the estimator waited for, OFFBOARD, LAND, the disarm)."""
    flight = sitl_verdict.service_flight(CONFIG, ("figure8", "attitude", "ssnn-appc"), FLIGHT_TIMEOUT_S)
    sitl_verdict.fly_trusted(vehicle, flight, check_mission, tmp_path)


def test_px4_pos_hover_rates(vehicle, tmp_path):
    """Proves: px4-pos, the ``rates`` output (thrust and body rates through PX4's rate controller, PX4's own
    SET_ATTITUDE_TARGET type mask), supervisor on, from the ground to landed and disarmed, tracked by the truth (the
    hover: the module docstring says why not the square)."""
    flight = sitl_verdict.service_flight(CONFIG, ("hover", "rates", "px4-pos"), FLIGHT_TIMEOUT_S)
    sitl_verdict.fly_trusted(vehicle, flight, check_mission, tmp_path)


def check_own(f: dict) -> None:
    judged = sitl_yardstick.judged_landed(f, "PX4 OFFBOARD position figure8", ground_tolerance_m=None)  # (as above)
    # the yardstick's accuracy is PX4's, not ours: on the pose it lags figure8 by 0.5-0.6 m RMS (measured; its
    # worst 0.8 m), past our 0.5 m "tracked". What is asserted is that it flew the path (a bound a wandering flight
    # breaks) on a good estimate, not that PX4 tracks it within our own rule
    assert (judged["estimate_fit"] or {}).get("rms_m", float("inf")) < ESTIMATE_OFF_M, judged["estimate_fit"]
    assert max(judged["rms_m"].values()) < 1.0 and judged["max_after_settle_m"] < 1.5, judged


def test_px4_own_position_controller(vehicle, tmp_path):
    """Proves: the yardstick flies, PX4's own position controller in OFFBOARD on the figure8 reference, from the
    ground to AUTO.LAND and the disarm, tracked by the truth the same way: what a user gets without us."""
    sitl_verdict.fly_trusted(vehicle, lambda v, run: sitl_yardstick.fly_settled(v, CONFIG, run), check_own,
                             tmp_path)
