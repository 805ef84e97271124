"""The inner loop on floats and compiled (issue 11) is the array form bit for bit: ``rates_to_torque`` and the end
of ``attitude_to_rates`` against the NumPy code they replaced, over random states, with saturation, the landed
reset and the anti-windup; the compiled laws against their Python source."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from offboard.model import frames
from simbridge import inner_loop
from simbridge.inner_loop import AttitudeRateController, quat_normalise


def _rates_to_torque_arrays(c, integral, euler_rad, euler_rate_rad_s, rate_sp_frd, dt_s, landed):
    """The NumPy form (before issue 11), on its own copy of the integral."""
    rate_sp = np.minimum(np.maximum(rate_sp_frd, -c._rate_max), c._rate_max)
    rate = frames.paper_rates_to_frd_body_rates(euler_rad, euler_rate_rad_s)
    err = rate_sp - rate
    if landed:
        integral[:] = 0.0
    alpha_frd = c._kp_rate * err + integral
    euler_acc = frames.frd_body_rates_to_paper_rates(euler_rad, alpha_frd)
    torque = c.J * euler_acc
    tmax = c.torque_max
    if not landed:
        lim = c.gains.integral_limit_rad_s2
        for i in range(3):
            if -tmax[i] < torque[i] < tmax[i]:
                integral[i] = min(max(integral[i] + c._ki_rate[i] * err[i] * dt_s, -lim), lim)
    return rate_sp, np.minimum(np.maximum(torque, -tmax), tmax)


def test_rates_to_torque_on_floats_is_the_array_form():
    c = AttitudeRateController([0.0347, 0.0458, 0.0977], [1.5, 1.5, 0.4])
    ref_integral = np.zeros(3)
    rng = np.random.default_rng(4)
    for k in range(20000):
        x = rng.normal(0.0, [0.5, 0.5, 2.0, 3.0, 3.0, 3.0])
        sp = rng.normal(0.0, 6.0, 3)
        landed = k % 53 == 0
        want_sp, want = _rates_to_torque_arrays(c, ref_integral, x[0:3], x[3:6], sp, 0.001, landed)
        got = c.rates_to_torque(x[0:3], x[3:6], sp, 0.001, landed=landed)
        assert np.array(got).tobytes() == want.tobytes(), k
        assert np.array(c.last_rate_sp_frd).tobytes() == want_sp.tobytes()
        assert c.integral.tobytes() == ref_integral.tobytes()


def test_attitude_to_rates_clip_on_floats():
    """The float clip is np.clip: the rates of a loop without limits, clipped by NumPy, are the limited loop's."""
    c = AttitudeRateController([0.0347, 0.0458, 0.0977], [1.5, 1.5, 0.4])
    free = AttitudeRateController([0.0347, 0.0458, 0.0977], [1.5, 1.5, 0.4],
                                  dataclasses.replace(c.gains, rate_max_rad_s=(math.inf,) * 3))
    rng = np.random.default_rng(5)
    rm = np.asarray(c.gains.rate_max_rad_s)
    clipped = 0
    for _ in range(5000):
        q = quat_normalise(tuple(rng.normal(size=4)))
        q_sp = quat_normalise(tuple(rng.normal(size=4)))
        ff = (0.0, 0.0, float(rng.normal(0.0, 3.0)))  # (of the feed-forward, this loop flies the yaw rate)
        want = np.clip(np.array(free.attitude_to_rates(q, q_sp, ff)), -rm, rm)
        got = c.attitude_to_rates(q, q_sp, ff)
        assert np.array(got).tobytes() == want.tobytes()
        clipped += bool(np.any(np.abs(want) == rm))
    assert clipped > 100


def _same(a, b) -> bool:
    """Equal bit for bit, except that any NaN equals any NaN (a NaN's sign is not kept alike: compiled, -x of a NaN
    is a subtraction from -0.0, which leaves its sign bit)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    nan = np.isnan(a)
    return bool(np.array_equal(nan, np.isnan(b)) and a[~nan].tobytes() == b[~nan].tobytes())


def test_compiled_laws_are_the_python_laws_bit_for_bit():
    """The compiled attitude and rate laws (issue 11) against their own Python source (``py_func``), over random
    states, setpoints and integrators, with saturation, the landed reset, the 180 deg tilt error and a NaN."""
    if not hasattr(inner_loop.rate_loop_kernel, "py_func"):
        pytest.skip("OFFBOARD_NO_JIT=1: the laws run as Python")
    c = AttitudeRateController([0.0347, 0.0458, 0.0977], [1.5, 1.5, 0.4])
    rng = np.random.default_rng(6)
    compiled_integral, python_integral = np.zeros(3), np.zeros(3)
    for k in range(20000):
        e = rng.normal(0.0, [0.5, 0.5, 3.0, 3.0, 3.0])
        sp = rng.normal(0.0, 6.0, 3)
        if k % 997 == 0:
            sp[k % 3] = math.nan
        landed = k % 53 == 0
        args = (tuple(float(v) for v in e), tuple(float(v) for v in sp))
        got = inner_loop.rate_loop_kernel(*args, compiled_integral, c._rate_consts, 0.001, landed)
        want = inner_loop.rate_loop_kernel.py_func(*args, python_integral, c._rate_consts, 0.001, landed)
        assert _same(got, want), k
        assert _same(compiled_integral, python_integral), k
        if k % 997 == 0:  # a NaN setpoint poisons that axis's integrator alike; start both afresh
            compiled_integral[:] = python_integral[:] = 0.0
        q = quat_normalise(tuple(rng.normal(size=4)))
        q_sp = quat_normalise(tuple(rng.normal(size=4)))
        if k % 101 == 0:  # the setpoint's body z opposite the vehicle's: the full-setpoint branch
            q_sp = inner_loop.quat_multiply(q, (0.0, 1.0, 0.0, 0.0))
        ff = float(rng.normal(0.0, 3.0))
        got = inner_loop.attitude_rates_kernel(q, q_sp, ff, c._attitude_consts)
        want = inner_loop.attitude_rates_kernel.py_func(q, q_sp, ff, c._attitude_consts)
        assert _same(got, want), k
