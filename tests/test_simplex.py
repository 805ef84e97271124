"""The Simplex switch (issue 21, offboard/control/simplex.py): the recoverability test, the bumpless take-over of
the px4-pos safety controller, and a switch to it and back in an offline flight."""

import math
import sys

import numpy as np
import pytest

from conftest import PAPER, ROOT
from offboard.config import load_config
from offboard.control.px4_pos import PX4PositionController
from offboard.control.registry import make_controller
from offboard.control.simplex import SimplexController, in_recovery_region, recoverability
from offboard.control.types import Reference, VehicleState

sys.path.insert(0, str(ROOT / "bench"))
import stress  # noqa: E402


@pytest.fixture(scope="module")
def cfg():
    # every reason (the switch's mechanics, as the paper's envelope law needs them); paper.toml's "flight" below
    return load_config(PAPER, ["simplex.enabled=true", "supervisor.enabled=true", "simplex.triggers=all"])


def _quiet():
    x = np.zeros(12)
    x[2] = 1.0
    return x, np.array([0.0, 0.0, 1.0]), np.zeros(6), np.full(6, 0.5)


def test_a_quiet_step_is_recoverable_and_each_test_fires_alone(cfg):
    c = cfg.simplex
    x, p, e, rho = _quiet()
    assert recoverability(x, p, (e, rho), 0.0, 0.0, (x.copy(), p), c) == []
    assert in_recovery_region(x, p, c)
    e2 = e.copy()
    e2[4] = 0.5 * (1 - c.min_margin) + 0.01  # |e|/rho just past 1 - min_margin on theta
    assert recoverability(x, p, (e2, rho), 0.0, 0.0, None, c) == ["margin"]
    assert recoverability(x, p, (e, rho), c.max_saturation_duty + 0.01, 0.0, None, c) == ["saturation"]
    xt = x.copy()
    xt[6] = c.max_tilt_rad + 0.01
    assert "tilt" in recoverability(xt, p, (e, rho), 0.0, 0.0, None, c)
    xr = x.copy()
    xr[10] = c.max_tilt_rate_rad_s + 0.1
    assert recoverability(xr, p, (e, rho), 0.0, 0.0, None, c) == ["tilt rate"]
    ahead = x.copy()
    ahead[7] = c.max_predicted_tilt_rad + 0.01
    assert recoverability(x, p, (e, rho), 0.0, 0.0, (ahead, p), c) == ["predicted tilt"]
    far = x.copy()
    far[0] = c.max_error_m + 0.01
    assert set(recoverability(far, p, (e, rho), 0.0, 0.0, None, c)) == {"error"}
    assert recoverability(far, p, (e, rho), 0.0, None, None, c, math.inf) == [], \
        "the start-up's first half: the error tests are not applied"
    assert recoverability(far, p, (e, rho), 0.0, None, None, c, c.max_error_m + 0.02) == [], \
        "the second half: the start-up allowance is on top of max_error_m"
    assert recoverability(far, p, (e, rho), 0.0, None, None, c, c.max_error_m) == ["error"], \
        "without an allowance left the start-up is judged as the flight (issue 21: no drift unjudged for 10 s)"
    grow = x.copy()
    grow[0] = c.growth_floor_m + 0.05
    assert recoverability(grow, p, (e, rho), 0.0, c.max_error_growth_m_s + 0.1, None, c) == ["error growth"]
    assert recoverability(grow, p, (e, rho), 0.0, None, None, c) == [], \
        "the growth test waits for arm_after_s (the start-up is the envelope's)"
    assert not in_recovery_region(far, p, c) and not in_recovery_region(xt, p, c)


def test_the_flight_triggers_switch_on_the_path_alone():
    """paper.toml's [simplex] triggers = "flight": the APPC's own state (margin, saturation, tilt, tilt rate,
    predicted tilt) no longer switches, the error, its growth and the predicted error still do."""
    c = load_config(PAPER, ["simplex.enabled=true", "supervisor.enabled=true"]).simplex
    assert c.triggers == "flight"
    x, p, e, rho = _quiet()
    bad = x.copy()
    bad[6], bad[10] = c.max_tilt_rad + 0.3, c.max_tilt_rate_rad_s + 1.0
    e2 = e.copy()
    e2[4] = 0.49
    ahead = x.copy()
    ahead[7] = c.max_predicted_tilt_rad + 0.1
    assert recoverability(bad, p, (e2, rho), 1.0, 0.0, (ahead, p), c) == [], "the APPC's state alone: no switch"
    far = bad.copy()
    far[0] = c.max_error_m + 0.01
    assert recoverability(far, p, (e2, rho), 1.0, 0.0, (ahead, p), c) == ["error"]
    grow = x.copy()
    grow[0] = c.growth_floor_m + 0.05
    assert recoverability(grow, p, (e2, rho), 1.0, c.max_error_growth_m_s + 0.1, None, c) == ["error growth"]
    off = x.copy()
    off[0] = c.max_error_m + 0.01
    assert recoverability(x, p, (e, rho), 0.0, 0.0, (off, p), c) == ["predicted error"]


def test_the_tilt_tests_switch_only_once_they_have_held_tilt_trigger_s(cfg):
    """PX4's failure detector's FD_FAIL_R_TTRI as the model: a tilt or predicted tilt past its limit for less than
    ``tilt_trigger_s`` (one noisy step, or a short slew) does not switch; held that long without a break it does; a
    break restarts the count; the other reasons are not delayed."""
    c = cfg.simplex
    assert 0.0 < c.tilt_trigger_s < c.horizon_s, "a predicted tilt must still switch before it is reached"
    sim = SimplexController(cfg, make_controller("ssnn-appc", cfg), PX4PositionController(cfg))
    dt, t = 0.001, 20.0
    assert sim._persisted(t, ["predicted tilt"]) == [], "one step's prediction does not switch"
    n = int(round(c.tilt_trigger_s / dt))
    for k in range(1, n):
        assert sim._persisted(t + k * dt, ["predicted tilt", "margin"]) == ["margin"], k
    assert sim._persisted(t + n * dt, ["predicted tilt"]) == ["predicted tilt"], "held tilt_trigger_s: it switches"
    assert sim._persisted(t + (n + 1) * dt, []) == [] and sim._persisted(t + (n + 2) * dt, ["tilt"]) == []
    assert sim._persisted(t + (n + 3) * dt, ["predicted tilt"]) == [], "a break restarts the count"
    assert sim._persisted(t + (n + 3 + n) * dt, ["predicted tilt", "tilt rate"]) == ["predicted tilt", "tilt rate"]
    assert sim._persisted(t + (n + 4 + n) * dt, ["tilt rate", "saturation"]) == ["tilt rate", "saturation"]


def test_the_take_over_is_bumpless(cfg):
    """px4-pos started from the vehicle and the APPC's last thrust asks, on its first step, for that thrust along
    the measured attitude; a plain reset does not (so the test can fail)."""
    state, ref = VehicleState(), Reference()
    state.position_m[:] = (0.3, -0.2, 10.0)
    ref.position_m[:] = (0.0, 0.0, 10.0)
    state.velocity_m_s[:] = (0.5, 0.2, -0.1)
    state.euler_rad[:] = (0.12, -0.08, 0.3)
    ref.yaw_rad = 0.3
    thrust = 24.0
    px4 = PX4PositionController(cfg)
    px4.take_over(5.0, state, ref, thrust)
    out = px4.update(5.0 + cfg.scenario.dt_s, state, ref)
    assert out.thrust_N == pytest.approx(thrust, rel=1e-6)
    assert out.desired_euler_rad[0] == pytest.approx(0.12, abs=1e-6)
    assert out.desired_euler_rad[1] == pytest.approx(-0.08, abs=1e-6)
    cold = PX4PositionController(cfg)
    cold.reset()
    first = cold.update(5.0, state, ref)
    assert abs(first.thrust_N - thrust) > 1.0 or abs(first.desired_euler_rad[0] - 0.12) > 0.05


def test_the_switch_is_made_by_the_registry_only_for_the_appc(cfg):
    assert isinstance(make_controller("ssnn-appc", cfg), SimplexController)
    assert not isinstance(make_controller("ft-do", cfg), SimplexController)
    assert not isinstance(make_controller("ssnn-appc", load_config(PAPER)), SimplexController)


@pytest.mark.parametrize("observed", [True, False])
def test_a_kalman_front_end_follows_the_flight_while_the_safety_controller_flies(observed, monkeypatch):
    """x500.toml's APPC flies behind a Kalman filter ([estimator] kind = "kalman"). While px4-pos flies, the filter
    takes every measurement (KalmanFrontEnd.observe), so at the switch back the APPC sees where the vehicle is, and
    the Simplex's ``seen`` (the run log's true errors) is what the flying controller acted on. Without ``observe``
    the filter holds the switch's state: the vehicle 3 m away, the APPC's first error is 3 m (measured in flight:
    3.19 m against a true 0.26 m, then counted `lost`)."""
    from offboard.control.estimator import KalmanFrontEnd

    if not observed:
        monkeypatch.delattr(KalmanFrontEnd, "observe")
    x500 = load_config(ROOT / "configs" / "airframes" / "x500.toml",
                       ["simplex.enabled=true", "supervisor.enabled=true", "noise.profile=none",
                        "simplex.min_dwell_s=100"])  # (no switch back but the test's)
    ctrl = make_controller("ssnn-appc", x500)
    assert isinstance(ctrl.primary, KalmanFrontEnd)
    state, ref = VehicleState(), Reference()
    state.position_m[:] = ref.position_m[:] = (0.0, 0.0, 5.0)
    dt, t = x500.scenario.dt_s, 0.0
    for _ in range(500):
        t += dt
        ctrl.update(t, state, ref)
    ctrl._to_safety(t, state, ref, ctrl.primary.inner.out.thrust_N, ["margin"])
    for k in range(3000):  # 3 s under px4-pos: the vehicle (and its reference) drift 3 m east at 1 m/s
        t += dt
        state.position_m[0] = ref.position_m[0] = (k + 1) * dt
        state.velocity_m_s[0] = ref.velocity_m_s[0] = 1.0
        ctrl.update(t, state, ref)
        assert np.array_equal(ctrl.seen.position_m, state.position_m)  # px4-pos acts on the measurement
    ctrl._to_primary(t + dt, state)
    ctrl.primary.update(t + dt, state, ref)
    err = float(np.linalg.norm(ctrl.primary.seen.position_m - state.position_m))
    if observed:
        assert err < 0.01, err
    else:
        assert err > 1.0, err


def test_a_flight_switches_to_the_safety_controller_and_back():
    """A tilt limit the start-up breaks (0.5 rad; the paper run tilts 0.545 rad at 0.2 s): px4-pos flies the
    start-up, the APPC takes the vehicle back once it sits in the recovery region, and then tracks (measured: back
    at 7.3 s, max error after 10 s 0.059 m)."""
    import offboard.control.simplex as sx
    from offboard.runlog import summarize
    from offboard.sim import run_simulation

    cfg = load_config(PAPER, ["supervisor.enabled=true", "simplex.enabled=true", "simplex.triggers=all",
                              "simplex.max_tilt_rad=0.5",
                              "simplex.back_tilt_rad=0.3", "simplex.tilt_trigger_s=0"])  # (the start-up's is brief)
    res = run_simulation(cfg, "ssnn-appc", 16.0, progress=False)
    s = summarize(res)
    assert stress.setpoints_sane(res) and not s["nonfinite"]
    sw = s["safety_switches"]
    assert sw and sw[0]["reasons"] == ["tilt"] and sw[0]["at_s"] < 0.5, sw
    assert sw[0]["back_at_s"] is not None and sw[0]["back_at_s"] - sw[0]["at_s"] >= cfg.simplex.min_dwell_s
    assert s["outcome"] == "degraded" and s["safety_s"] > 1.0 and s["simplex"] is True
    assert any(r.startswith("safety controller flew") for r in s["degraded_reasons"])
    assert s["max_position_error_m"] < 0.2, "the APPC tracks again after taking the vehicle back"
    assert s["handed_over_at_s"] is None and s["lost_at_s"] is None
    assert sx.REASONS  # (the module's reasons are the ones the summary names)
    assert math.isfinite(s["rms_position_m"]["10-30"] or 0.0)


from hypothesis import given, settings, strategies as st  # noqa: E402

_f = st.floats(-30, 30)


@settings(max_examples=60, deadline=None)
@given(st.lists(_f, min_size=3, max_size=3), st.lists(st.floats(-10, 10), min_size=3, max_size=3),
       st.tuples(st.floats(-1.4, 1.4), st.floats(-1.4, 1.4), st.floats(-4, 4)),
       st.lists(st.floats(-8, 8), min_size=3, max_size=3), st.floats(-100.0, 100.0),
       st.sampled_from([0.0, math.nan, math.inf]), st.booleans())
def test_every_setpoint_through_the_switch_is_finite_and_within_the_limits(p, v, eul, deul, thrust, bad, back):
    """Whatever the state, the APPC's last thrust (even absurd or non-finite) and the switching (a tilt limit that
    fires at once; a recovery region that takes the vehicle back at once or never), every output is finite and
    within the [model] limits (4)."""
    over = ["simplex.enabled=true", "simplex.triggers=all", "simplex.max_tilt_rad=0.01", "simplex.back_tilt_rad=0.005",
            "simplex.min_dwell_s=0", "simplex.back_hold_s=0", "simplex.tilt_trigger_s=0"]
    if back:
        over += ["simplex.back_error_m=1000", "simplex.max_error_m=2000", "simplex.startup_max_error_m=3000", "simplex.back_tilt_rad=1.5",
                 "simplex.max_tilt_rad=1.55", "simplex.back_tilt_rate_rad_s=100", "simplex.max_tilt_rate_rad_s=200"]
    cfg = load_config(PAPER, over)
    m = cfg.model
    ctrl = make_controller("ssnn-appc", cfg)
    px4 = PX4PositionController(cfg)
    state, ref = VehicleState(), Reference()
    state.position_m[:], state.velocity_m_s[:], state.euler_rad[:], state.euler_rate_rad_s[:] = p, v, eul, deul
    px4.take_over(1.0, state, ref, thrust + bad)
    outs = [px4.update(1.001, state, ref)]
    for k in range(6):
        if k == 3:
            state.velocity_m_s[0] = bad if bad else v[0]
        elif k == 4:
            state.velocity_m_s[0] = v[0]
        outs.append(ctrl.update(0.001 * k, state, ref))
    for out in outs:
        assert math.isfinite(out.thrust_N) and 0.0 <= out.thrust_N <= m.thrust_max_N
        assert np.all(np.isfinite(out.torque_N_m)) and np.all(np.abs(out.torque_N_m) <= m.torque_max_N_m)
        assert np.all(np.isfinite(out.desired_euler_rad)) and np.all(np.isfinite(out.euler_rate_command_rad_s))
    if math.acos(math.cos(eul[0]) * math.cos(eul[1])) > 0.02 and not back:
        assert ctrl.switches and ctrl.on_safety, "the switching was exercised"


def test_over_mavlink_the_service_flies_the_switch_and_reports_it(tmp_path):
    """The service (lockstep, the built-in vehicle, torque output) with the same forced switch as offline: px4-pos
    flies the start-up and SSNN-APPC takes the vehicle back, the summary says when and why (measured: 0.165 s to
    7.301 s, as offline)."""
    import json

    from service_procs import Proc, free_port

    args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--mission", "paper", "--duration",
            "12", "--no-zenoh", "--quiet", "--out", tmp_path / "run", "--set", "supervisor.enabled=true", "--set",
            "simplex.enabled=true", "--set", "simplex.triggers=all", "--set", "simplex.max_tilt_rad=0.5", "--set", "simplex.back_tilt_rad=0.3",
            "--set", "simplex.tilt_trigger_s=0"]  # (the start-up's tilt is brief, as offline)
    with Proc("offboard", args, tmp_path, "service", timeout_s=400) as svc:
        assert svc.wait() == 0, svc.stderr[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    sw = s["safety_switches"]
    assert s["simplex"] is True and len(sw) == 1 and sw[0]["reasons"] == ["tilt"], sw
    assert sw[0]["at_s"] < 0.5 and sw[0]["back_at_s"] is not None and sw[0]["back_at_s"] < 10.0
    assert s["outcome"] == "degraded" and s["safety_s"] > 1.0 and s["ran_to_end"] and not s["nonfinite"]
    assert s["neurons"]["position"]["min"] > 0, "the neuron counts stay the APPC's while px4-pos flies"
