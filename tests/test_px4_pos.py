"""The px4-pos yardstick (offboard/control/px4_pos.py, px4_att.py): its pieces against hand-computed values, as PX4
tests them beside the law (ControlMathTest.cpp, PositionControlTest.cpp, AttitudeControlTest.cpp), a property test
of its limits, and closed-loop flights offline."""

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from offboard.config import load_config
from offboard.control.px4_att import (PX4AttitudeParams, RateController, attitude_rates, body_rates_to_euler_rates,
                                      euler_rates_to_body_rates, euler_to_quaternion, quaternion_between)
from offboard.control.px4_pos import (POS_STATE_SIZE, PX4PosParams, acceleration_to_thrust, constrain_xy,
                                      limit_thrust, limit_tilt, thrust_to_attitude, velocity_control)
from offboard.control.registry import make_controller
from offboard.control.types import Reference, VehicleState

ROOT = Path(__file__).resolve().parents[1]
X500 = ROOT / "configs" / "airframes" / "x500.toml"
PAR = PX4PosParams()
G = 9.8
S2 = math.sqrt(0.5)
C = PAR.position_constants(0.5, G, 1.0)  # hover thrust 0.5
CA = PAR.attitude.attitude_constants()


def _vc(vel_sp, z_int=0.0, dt=0.01, vel=(0.0, 0.0, 0.0)):
    """velocity_control from rest, vel_int = (0, 0, z_int): (the integral after, demand, thrust, acc)."""
    st = np.zeros(POS_STATE_SIZE)
    st[2] = z_int
    demand, thr, acc = velocity_control(vel_sp, vel, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), st, C, dt)
    return st[0:3].copy(), demand, thr, acc


def _rotation(phi, theta, psi):
    """R = Rz(psi) Ry(theta) Rx(phi) (paper frame), for checking attitudes."""
    cf, sf, ct, stt, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi),
                               math.sin(psi))
    return np.array([[cp * ct, cp * stt * sf - sp * cf, cp * stt * cf + sp * sf],
                     [sp * ct, sp * stt * sf + cp * cf, sp * stt * cf - cp * sf],
                     [-stt, ct * sf, ct * cf]])


# ---------------------------------------------------------------------------------------------- ControlMath

@pytest.mark.parametrize("thrust, yaw, euler", [
    ((1.0, 0.0, 1.0), 0.0, (0.0, math.pi / 4, 0.0)),  # forward (+x) tilt: pitch +45 deg
    ((0.0, 1.0, 1.0), 0.0, (-math.pi / 4, 0.0, 0.0)),  # +y (left): roll -45 deg
    ((1.0, 0.0, 1.0), math.pi / 2, (math.pi / 4, 0.0, math.pi / 2)),  # facing +y, thrust toward +x: roll
    ((0.0, 0.0, 0.4), 0.7, (0.0, 0.0, 0.7)),  # level: only the yaw
    ((0.0, 0.0, 0.0), -1.2, (0.0, 0.0, -1.2)),  # no direction: level (bodyzToAttitude's safe value)
])
def test_thrust_to_attitude_by_hand(thrust, yaw, euler):
    np.testing.assert_allclose(thrust_to_attitude(*thrust, yaw), euler, atol=1e-12)


@given(st.tuples(*[st.floats(-5, 5)] * 2, st.floats(0.05, 5)), st.floats(-math.pi, math.pi))
def test_thrust_to_attitude_points_body_z_along_the_thrust(t, yaw):
    phi, theta, psi = thrust_to_attitude(*t, yaw)
    R = _rotation(phi, theta, psi)
    np.testing.assert_allclose(R[:, 2], np.array(t) / np.linalg.norm(t), atol=1e-9)
    assert abs(math.remainder(psi - yaw, 2 * math.pi)) < 1e-9  # body x in the heading's vertical plane
    assert abs(R[1, 0] * math.cos(yaw) - R[0, 0] * math.sin(yaw)) < 1e-9


def test_limit_tilt_at_mpc_tiltmax_air():
    t = math.radians(45.0)
    s60, c60 = math.sin(math.radians(60)), math.cos(math.radians(60))
    np.testing.assert_allclose(limit_tilt(s60, 0.0, c60, t), (S2, 0.0, S2), atol=1e-12)
    np.testing.assert_allclose(limit_tilt(0.0, -s60, c60, t), (0.0, -S2, S2), atol=1e-12)
    inside = (math.sin(0.3) * 0.6, math.sin(0.3) * 0.8, math.cos(0.3))
    np.testing.assert_allclose(limit_tilt(*inside, t), inside, atol=1e-12)
    np.testing.assert_allclose(limit_tilt(0.0, 0.0, -1.0, t), (S2, 0.0, S2), atol=1e-12)  # the corner case: x


def test_acceleration_to_thrust():
    # a_x = g asks for exactly 45 deg; hover 0.5 -> collective 0.5 / cos 45
    np.testing.assert_allclose(acceleration_to_thrust(G, 0, 0, 0.5, G, math.radians(45), 0.12), (0.5, 0, 0.5))
    # twice that is limited to MPC_TILTMAX_AIR (same vector)
    np.testing.assert_allclose(acceleration_to_thrust(2 * G, 0, 0, 0.5, G, math.radians(45), 0.12), (0.5, 0, 0.5))
    # falling faster than g: MPC_THR_MIN, level
    np.testing.assert_allclose(acceleration_to_thrust(0, 0, -2 * G, 0.5, G, math.radians(45), 0.12), (0, 0, 0.12))
    # climbing at g doubles the hover thrust; coupled (MPC_ACC_DECOUPLE = 0), the tilt sees the climb too
    np.testing.assert_allclose(acceleration_to_thrust(0, 0, G, 0.5, G, 1.0, 0.12), (0, 0, 1.0))
    c = acceleration_to_thrust(G, 0, G, 0.5, G, 1.0, 0.12, decouple=False)
    assert math.atan2(c[0], c[2]) == pytest.approx(math.atan(0.5))


def test_constrain_xy_keeps_the_p_part_first():
    np.testing.assert_allclose(constrain_xy(3, 0, 0, 4, 5), (3, 4))
    np.testing.assert_allclose(constrain_xy(3, 0, 0, 4, 4), (3, math.sqrt(7)))  # |(3, s)| = 4
    np.testing.assert_allclose(constrain_xy(6, 0, 0, 4, 5), (5, 0))  # the P part alone exceeds: it wins
    np.testing.assert_allclose(constrain_xy(0, 0, 0, 8, 5), (0, 5))  # no P part: the feed-forward, limited


def test_thrust_priority_is_vertical_with_a_horizontal_margin():
    """PositionControl::_velocityControl: the vertical thrust first, keeping MPC_THR_XY_MARG (0.3) for the
    horizontal; the horizontal then gets what MPC_THR_MAX (1) leaves."""
    np.testing.assert_allclose(limit_thrust(0, 0, 1.2, 1.0, 0.3), (0, 0, 1.0))
    np.testing.assert_allclose(limit_thrust(0.5, 0, 1.0, 1.0, 0.3), (0.3, 0, math.sqrt(0.91)))
    np.testing.assert_allclose(limit_thrust(0.9, 0, 0.6, 1.0, 0.3), (0.8, 0, 0.6))  # z kept, xy cut
    np.testing.assert_allclose(limit_thrust(0.3, 0.4, 0.5, 1.0, 0.3), (0.3, 0.4, 0.5))  # inside: unchanged
    np.testing.assert_allclose(limit_thrust(0.2, 0, 1.5, 1.0, 0.3), (0.2, 0, math.sqrt(0.96)))  # margin > |xy|


# -------------------------------------------------------------------------------------------- anti-windup

def test_vertical_anti_windup_at_the_thrust_limits():
    for vz in (10.0, -10.0):  # thrust at MPC_THR_MAX pushing up / at MPC_THR_MIN pushing down
        vi, demand, _, _ = _vc((0.0, 0.0, vz), z_int=0.5)
        assert vi[2] == 0.5
        assert demand[2] >= 1.0 if vz > 0 else demand[2] == pytest.approx(PAR.thr_min)
    vi, _, _, _ = _vc((0.0, 0.0, 0.1), z_int=0.5)
    assert vi[2] == pytest.approx(0.5 + 0.1 * PAR.z_vel_i * 0.01)


def test_horizontal_tracking_anti_windup():
    """Saturated (tilt limit): the integrator sees the error less 2 / MPC_XY_VEL_P_ACC times the acceleration that
    was not produced; unsaturated it sees the error."""
    vi, _, thr, acc = _vc((10.0, 0.0, 0.0))
    assert acc[0] == pytest.approx(18.0)
    np.testing.assert_allclose(thr, (0.5, 0, 0.5), atol=1e-12)  # 45 deg at hover 0.5
    e = 10.0 - 2.0 / 1.8 * (18.0 - 0.5 * G / 0.5)
    assert vi[0] == pytest.approx(e * 0.4 * 0.01)
    vi, _, _, _ = _vc((0.1, 0.0, 0.0))
    assert vi[0] == pytest.approx(0.1 * 0.4 * 0.01, rel=1e-9)


def test_vertical_integral_is_kept_within_g():
    vi, _, _, _ = _vc((0.0, 0.0, 0.0), z_int=50.0, dt=0.0)
    assert vi[2] == G


# ------------------------------------------------------------------------------------- attitude and rate loops

def test_attitude_p_law_by_hand():
    par = CA
    level = euler_to_quaternion(0, 0, 0)
    assert attitude_rates(level, level, 0.0, par) == (0.0, 0.0, 0.0)
    r = attitude_rates(level, euler_to_quaternion(0.1, 0, 0), 0.0, par)
    np.testing.assert_allclose(r, (2 * math.sin(0.05) * 4.0, 0, 0), atol=1e-12)  # MC_ROLL_P
    # yaw only: the yaw weight scales the angle, the yaw gain is divided by it: 2 sin(0.4 * 0.5 / 2) * 2.8 / 0.4
    r = attitude_rates(level, euler_to_quaternion(0, 0, 0.5), 0.0, par)
    np.testing.assert_allclose(r, (0, 0, 2 * math.sin(0.1) * 2.8 / 0.4), atol=1e-12)
    # a large error is limited to MC_ROLLRATE_MAX; the yaw-rate feed-forward adds about world z
    r = attitude_rates(level, euler_to_quaternion(1.2, 0, 0), 0.3, par)
    assert r[0] == pytest.approx(math.radians(220)) and r[2] == pytest.approx(0.3)


def test_quaternion_between_opposite_vectors():
    q = quaternion_between((0.0, 0.0, 1.0), (0.0, 0.0, -1.0))
    assert q[0] == pytest.approx(0.0) and math.hypot(q[1], q[2]) == pytest.approx(1.0)


@given(st.floats(-1.4, 1.4), st.floats(-1.4, 1.4), *[st.floats(-5, 5)] * 3)
def test_kinematics_round_trip(phi, theta, a, b, c):
    body = euler_rates_to_body_rates(phi, theta, a, b, c)
    np.testing.assert_allclose(body_rates_to_euler_rates(phi, theta, *body), (a, b, c), atol=1e-9)


def test_rate_loop_gains_are_normalised_by_the_torque_authority(cfg):
    """MC_ROLLRATE_P = 0.15: 0.15 tau_max per rad/s at level (module docstring of px4_att); the integral grows by
    MC_ROLLRATE_I e dt and is frozen while the output is saturated in its direction."""
    rc = RateController(PX4AttitudeParams(), cfg.model.torque_max_N_m, cfg.model.inertia_kg_m2)
    tau = rc.update((0.0, 0.0, 0.0), (1.0, -0.5, 0.0), 0.0, 0.0, 0.001)
    np.testing.assert_allclose(tau, (0.15 * 80, -0.5 * 0.15 * 80, 0.0), atol=1e-12)
    assert rc.integral[0] == pytest.approx(0.2 * 1.0 * 0.001 * (1 - (1 / math.radians(400)) ** 2))
    rc.reset()
    rc.update((0.0, 0.0, 0.0), (20.0, 0.0, 0.0), 0.0, 0.0, 0.001)  # u clipped at 1: no further windup
    assert rc.u[0] == 1.0 and rc.integral[0] == 0.0


# ------------------------------------------------------------------------------------------- the controller

def _state(p, v, eul, deul):
    s = VehicleState()
    s.position_m[:], s.velocity_m_s[:], s.euler_rad[:], s.euler_rate_rad_s[:] = p, v, eul, deul
    return s


def test_hover_at_the_reference_is_hover_thrust_level_and_zero_torque(cfg):
    ctrl = make_controller("px4-pos", cfg)
    ref = Reference()
    ref.position_m[:] = (1.0, 2.0, 3.0)
    out = ctrl.update(0.0, _state((1.0, 2.0, 3.0), (0, 0, 0), (0, 0, 0), (0, 0, 0)), ref)
    assert out.thrust_N == pytest.approx(cfg.model.mass_kg * cfg.model.gravity_m_s2)
    np.testing.assert_allclose(out.desired_euler_rad, 0, atol=1e-15)
    np.testing.assert_allclose(out.torque_N_m, 0, atol=1e-12)
    assert not out.saturated.any() and out.internals.nonfinite_events == 0


def test_interval_is_measured_and_clamped(cfg):
    ctrl = make_controller("px4-pos", cfg, 0.004)
    assert ctrl.interval(5.0) == 0.004  # first call: dt_s
    assert ctrl.interval(5.01) == pytest.approx(0.01)
    assert ctrl.interval(5.01) == 0.0 and ctrl.interval(4.0) == 0.0  # repeated or earlier: nothing integrates
    assert ctrl.interval(9.0) == 0.1  # a gap counts as MAX_INTERVAL_S


def test_nonfinite_input_gives_hover_and_is_counted(cfg):
    ctrl = make_controller("px4-pos", cfg)
    ref = Reference()
    ctrl.update(0.0, _state((0, 0, 0), (0, 0, 0), (0, 0, 0.3), (0, 0, 0)), ref)
    before = ctrl.vel_int.copy()
    out = ctrl.update(0.001, _state((0, math.nan, 0), (0, 0, 0), (0, 0, 0.3), (0, 0, 0)), ref)
    assert out.internals.nonfinite_events == 1
    assert out.thrust_N == pytest.approx(cfg.model.mass_kg * cfg.model.gravity_m_s2)
    assert np.all(out.torque_N_m == 0) and tuple(out.desired_euler_rad) == (0.0, 0.0, 0.3)
    np.testing.assert_array_equal(ctrl.vel_int, before)


def test_the_compiled_step_is_its_python_source(cfg):
    """px4_step compiled and as Python (its .py_func, the jitable pieces as Python) agree bit for bit."""
    from offboard.control.px4_pos import px4_step
    from offboard.model.scenario import PaperReference, initial_state

    if not hasattr(px4_step, "py_func"):
        pytest.skip("OFFBOARD_NO_JIT=1: nothing is compiled")
    a, b = make_controller("px4-pos", cfg), make_controller("px4-pos", cfg)
    bundles = b._bundles(b.out)  # (the Python source takes the bundles themselves, not the flat entry's leaves)
    b._step = lambda x, r, dt, *_: px4_step.py_func(x, r, dt, **bundles)
    x = initial_state(cfg.scenario)
    rng = np.random.default_rng(3)
    for k in range(200):
        ref = PaperReference().sample(0.004 * k, Reference())
        s = VehicleState.from_vector(x + rng.normal(0, 0.05, 12) * (k > 0))
        oa, ob = a.update(0.004 * k, s, ref), b.update(0.004 * k, s, ref)
        assert (oa.thrust_N, oa.thrust_demand_N) == (ob.thrust_N, ob.thrust_demand_N)
        for name in ("torque_N_m", "torque_demand_N_m", "desired_euler_rad", "euler_rate_command_rad_s",
                     "saturated"):
            np.testing.assert_array_equal(getattr(oa, name), getattr(ob, name))
    np.testing.assert_array_equal(a.st, b.st)
    np.testing.assert_array_equal(a.rs, b.rs)


_f = st.floats(allow_nan=False, allow_infinity=False)
_any = st.one_of(_f, st.sampled_from([math.nan, math.inf, -math.inf]))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.floats(-50, 50), min_size=3, max_size=3), st.lists(st.floats(-20, 20), min_size=3, max_size=3),
       st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-4, 4)),
       st.lists(st.floats(-10, 10), min_size=3, max_size=3), st.lists(st.floats(-50, 50), min_size=9, max_size=9),
       st.floats(-4, 4), st.floats(0.0, 0.05), st.lists(_any, min_size=2, max_size=2), st.booleans())
def test_outputs_are_finite_and_within_every_limit(cfg, p, v, eul, deul, refs, yaw, dt, wild, poison):
    ctrl = make_controller("px4-pos", cfg)
    ref = Reference()
    ref.position_m[:], ref.velocity_m_s[:], ref.acceleration_m_s2[:] = refs[0:3], refs[3:6], refs[6:9]
    ref.yaw_rad = yaw
    state = _state(p, v, eul, deul)
    tilt_max, m = PAR.tilt_max_rad, cfg.model
    lim = PAR.attitude.rate_max_rad_s
    for k in range(3):
        if poison and k == 1:  # one bad step, then the good values again
            state.velocity_m_s[0], ref.yaw_rate_rad_s = wild
        elif poison and k == 2:
            state.velocity_m_s[0], ref.yaw_rate_rad_s = v[0], 0.0
        out = ctrl.update(k * dt, state, ref)
        assert math.isfinite(out.thrust_N) and math.isfinite(out.thrust_demand_N)
        assert 0.0 < out.thrust_N <= m.thrust_max_N
        assert np.all(np.isfinite(out.torque_N_m)) and np.all(np.isfinite(out.torque_demand_N_m))
        assert np.all(np.abs(out.torque_N_m) <= m.torque_max_N_m)
        assert np.all(np.isfinite(out.desired_euler_rad)) and np.all(np.isfinite(out.euler_rate_command_rad_s))
        phi_d, theta_d = out.desired_euler_rad[:2]
        assert math.acos(min(1.0, math.cos(phi_d) * math.cos(theta_d))) <= tilt_max + 1e-9
        body = euler_rates_to_body_rates(*state.euler_rad[:2], *out.euler_rate_command_rad_s)
        if math.isfinite(state.euler_rad[0]) and out.internals.nonfinite_events == 0:
            assert all(abs(b) <= li * (1 + 1e-9) for b, li in zip(body, lim))
        ins = out.internals
        for name in ("rho", "eps", "delta_u", "d_hat", "position_error_m", "attitude_error_rad"):
            assert np.all(np.isfinite(getattr(ins, name))), name
    if poison and not all(math.isfinite(w) for w in wild):
        assert out.internals.nonfinite_events == 1


# ------------------------------------------------------------------------------------------------- closed loop

def _fly(config, mission, *sets, duration=None):
    from offboard.mission import load_mission
    from offboard.runlog import summarize
    from offboard.sim import run_simulation

    cfg = load_config(config, sets)
    r = run_simulation(cfg, "px4-pos", duration, progress=False, mission=load_mission(mission))
    return summarize(r)


def test_x500_hover_is_tracked():
    """Issue 21's tolerance (tracked only below 0.5 m) calls this hover degraded: measured max 0.542 m, never lost
    (it was "tracked" under the old 1 m rule)."""
    s = _fly(X500, "hover")
    assert s["outcome"] == "degraded" and not s["nonfinite"] and s["lost_at_s"] is None
    assert s["degraded_reasons"] and "tolerance" in s["degraded_reasons"][0]
    assert 0.5 <= s["max_position_error_m"] < 0.6
    assert s["rms_position_m"]["10-30"] < 0.6  # the paper's (65) pushes up to 1.6 m/s^2; PX4's I gains are slow


def test_x500_figure8_is_tracked_without_the_disturbance():
    s = _fly(X500, "figure8", "disturbance.kind=none")
    assert s["outcome"] == "tracked" and not s["nonfinite"]
    assert s["rms_position_m"]["10-30"] < 0.1 and s["rms_position_m"]["40-60"] < 0.1
    assert s["saturation_fraction"] < 0.01


def test_paper_scenario_is_tracked_to_the_jump(cfg):
    from offboard.runlog import summarize
    from offboard.sim import run_simulation

    s = summarize(run_simulation(cfg, "px4-pos", 30.0, progress=False))
    # issue 21: within 2 m all the way, but its max 0.681 m is past the 0.5 m tolerance: degraded, not tracked
    assert s["ran_to_end"] and not s["nonfinite"] and s["lost_at_s"] is None and s["outcome"] == "degraded"
    assert 0.5 <= s["max_position_error_m"] < 0.8
    assert s["rms_position_m"]["10-30"] < 0.5
