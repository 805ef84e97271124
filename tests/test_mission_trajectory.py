"""The trajectory maths of missions: quintic boundary values and timing, stops, curve ramps, and that each piece's
velocity and acceleration are the derivatives of its position (the controllers trust them)."""

import math

import numpy as np
import pytest

from offboard.control.types import Reference
from offboard.mission.segments import curve_timing
from offboard.mission.trajectory import (MIN_JERK_PEAK_ACCEL, MIN_JERK_PEAK_SPEED, CircleShape, Curve,
                                         GeronoShape, MotionLimits, Paper, Poly, SpeedRamp, brake, fit_quintic, move,
                                         quintic_coefficients)


def _peaks(piece, duration, n=4001):
    _, v, a = piece.states(np.linspace(0.0, duration, n))
    return np.linalg.norm(v, axis=1).max(), np.linalg.norm(a, axis=1).max()


def _derivatives_agree(piece, duration, h=1e-4, n=400):
    """Central differences of p and v match v and a at interior points."""
    tau = np.linspace(h, duration - h, n)
    p_lo, v_lo, _ = piece.states(tau - h)
    p_hi, v_hi, _ = piece.states(tau + h)
    _, v, a = piece.states(tau)
    assert np.allclose((p_hi - p_lo) / (2 * h), v, atol=1e-5)
    assert np.allclose((v_hi - v_lo) / (2 * h), a, atol=1e-4)


def test_quintic_meets_its_boundary_states():
    ends = [(1.0, -2.0, 0.5), (0.3, 0.1, -0.2), (0.0, 0.4, 0.0), (5.0, 1.0, 2.0), (0.0, -0.5, 0.1), (0.2, 0, 0)]
    T = 3.7
    piece = Poly(0.0, T, 0, quintic_coefficients(T, *ends))
    p, v, a = piece.states(np.array([0.0, T]))
    for got, want in zip((p[0], v[0], a[0], p[1], v[1], a[1]), ends):
        assert np.allclose(got, want, atol=1e-12)
    _derivatives_agree(piece, T)


def test_rest_to_rest_goto_peaks_at_the_limits():
    """Flash & Hogan's peaks: the fitted duration makes the binding limit exact and the other one hold."""
    for d, vmax, amax in ((10.0, 2.0, 2.0), (0.5, 2.0, 2.0), (3.0, 1.0, 5.0)):
        T, c = fit_quintic((0, 0, 0), (0, 0, 0), (0, 0, 0), (d, 0, 0), (0, 0, 0), (0, 0, 0), MotionLimits(vmax, amax))
        vp, ap = _peaks(Poly(0, T, 0, c), T)
        assert vp <= vmax * (1 + 1e-6) and ap <= amax * (1 + 1e-6)
        assert max(vp / vmax, ap / amax) == pytest.approx(1.0, abs=1e-3)
        assert vp == pytest.approx(MIN_JERK_PEAK_SPEED * d / T, rel=1e-4)
        assert ap == pytest.approx(MIN_JERK_PEAK_ACCEL * d / T ** 2, rel=1e-3)


def test_goto_from_a_moving_start_keeps_the_limits():
    for v0, a0 in (((1.5, 0.5, 0.0), (0.0, 0.0, 0.0)), ((-1.9, 0.0, 0.3), (0.5, -1.0, 0.0)), ((0, 0, 0), (1, 1, 0))):
        T, c = fit_quintic((0, 0, 2), v0, a0, (6, 3, 2), (0, 0, 0), (0, 0, 0), MotionLimits(2.0, 2.0))
        piece = Poly(0, T, 0, c)
        vp, ap = _peaks(piece, T)
        assert vp <= 2.0 * (1 + 1e-3) and ap <= 2.0 * (1 + 1e-3)
        p, v, a = piece.states(np.array([0.0, T]))
        assert np.allclose(v[0], v0) and np.allclose(a[0], a0) and np.allclose(p[1], (6, 3, 2), atol=1e-9)


def _chain(parts):
    pieces, t = [], 0.0
    for T, c in parts:
        pieces.append((Poly(t, t + T, 0, c), T))
        t += T
    return pieces


@pytest.mark.parametrize("v0, a0", [((0.0, 0.0, -0.7), (-1.25, 0.08, -0.9)), ((-1.9, 0.5, 0.0), (0.0, 0.0, 0.0)),
                                    ((0.0, 1.5, 0.0), (1.5, 0.0, 0.0))])
def test_a_long_move_from_a_moving_start_keeps_near_its_path(v0, a0):
    """A long quintic would carry the start's v and a along (T and T^2 terms) and swing metres off course: the
    move stops first instead, and stays within the limits and within a stopping distance of its path."""
    p0, p1 = np.array([2.6, -2.0, 3.6]), np.array([40.0, 0.0, 2.0])
    parts = move(p0, v0, a0, p1, (0, 0, 0), (0, 0, 0), MotionLimits(2.0, 2.0))
    for piece, T in _chain(parts):
        p, v, a = piece.states(np.linspace(0.0, T, 2001))
        assert np.linalg.norm(v, axis=1).max() <= 2.0 * (1 + 1e-3)
        assert np.linalg.norm(a, axis=1).max() <= 2.0 * (1 + 1e-3)
        assert p[:, 2].min() >= 2.0 - 1.0 and p[:, 2].max() <= 3.6 + 1.0
    end = _chain(parts)[-1]
    assert np.allclose(end[0].states(np.array([end[1]]))[0], p1)


def test_a_short_move_along_the_motion_does_not_stop_first():
    parts = move((0, 0, 2), (1.0, 0, 0), (0, 0, 0), (3.0, 0, 2), (0, 0, 0), (0, 0, 0), MotionLimits(2.0, 2.0))
    assert len(parts) == 1


def test_a_faster_end_state_raises_the_limit_to_it_not_beyond():
    """Joining (64) at 2.45 m/s with a 2 m/s limit: the fit aims at the end state's speed, and finds a T."""
    T, c = fit_quintic((0, 0, 3), (0, 0, 0), (0, 0, 0), (0, 0, 3), (0, 2.4, 0.5), (-0.72, 0, 0), MotionLimits(2.0, 2.0))
    vp, ap = _peaks(Poly(0, T, 0, c), T)
    assert vp <= math.hypot(2.4, 0.5) * (1 + 1e-3) and ap <= 2.0 * (1 + 1e-3)
    assert T < 10.0


def test_brake_stops_smoothly_where_the_quartic_says():
    p0, v0, a0 = np.array([1.0, 2.0, 3.0]), np.array([2.0, -1.0, 0.5]), np.array([-0.3, 0.0, -0.2])  # slowing
    T, c = brake(p0, v0, a0, MotionLimits(2.0, 2.0))
    piece = Poly(0, T, 0, c)
    assert abs(c[:, 5]).max() < 1e-9, "free end position: a quartic (Flash & Hogan, natural boundary condition)"
    p, v, a = piece.states(np.array([0.0, T]))
    assert np.allclose(v[1], 0, atol=1e-12) and np.allclose(a[1], 0, atol=1e-12)
    assert np.allclose(p[1], p0 + v0 * T / 2 + a0 * T * T / 12)
    vp, ap = _peaks(piece, T)
    assert vp <= np.linalg.norm(v0) * (1 + 1e-6) + 1e-9 and ap <= 2.0 * (1 + 1e-3)
    assert brake(p0, np.zeros(3), np.zeros(3), MotionLimits(2.0, 2.0))[0] == 0.0, "at rest: nothing to do"


@pytest.mark.parametrize("shape", [CircleShape((1, 2, 3), 2.5), GeronoShape((0, 0, 2), 4.0, 2.0),
                                   GeronoShape((1, -1, 0), 3.0, 3.0)])
@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_curves_start_and_end_at_rest_within_the_acceleration(shape, direction):
    speed, amax = 1.5, 2.0
    w, ramp = curve_timing(shape, speed, amax)
    span = direction * 2 * math.pi * 1.5
    piece = Curve(0.0, 0, shape, SpeedRamp(0.3, direction * w, ramp, span))
    d = piece.t1 - piece.t0
    p, v, a = piece.states(np.array([0.0, d]))
    assert np.allclose(v, 0, atol=1e-12) and np.allclose(a, 0, atol=1e-12)
    assert np.allclose(p[0], shape.point(0.3)[:3]) and np.allclose(p[1], shape.point(0.3 + span)[:3], atol=1e-9)
    vp, ap = _peaks(piece, d)
    assert vp == pytest.approx(speed, rel=1e-3) and ap <= amax * (1 + 1e-6)
    _derivatives_agree(piece, d)


def test_a_curve_too_tight_for_the_acceleration_is_refused():
    with pytest.raises(ValueError, match="lower the speed or widen the curve"):
        curve_timing(CircleShape((0, 0, 0), 1.0), 3.0, 2.0)


@pytest.mark.parametrize("piece", [
    Poly(0, 4.0, 0, quintic_coefficients(4.0, (0, 1, 2), (1, 0, 0), (0, 0.5, 0), (3, 0, 2), (0, 0, 0), (0, 0, 0))),
    Curve(0.0, 0, GeronoShape((0, 0, 2), 4.0, 2.0), SpeedRamp(0.0, 0.2, 1.2, 2 * math.pi)),
    Paper(0.0, 20.0, 0, (1.0, -2.0, 3.0)),
])
def test_the_scalar_sample_matches_the_vector_states(piece):
    out = Reference()
    taus = np.linspace(0.0, min(piece.t1 - piece.t0, 20.0), 257)
    p, v, a = piece.states(taus)
    for k, tau in enumerate(taus):
        piece.sample(float(tau), out)
        assert np.allclose(out.position_m, p[k], atol=1e-12) and np.allclose(out.velocity_m_s, v[k], atol=1e-12)
        assert np.allclose(out.acceleration_m_s2, a[k], atol=1e-12)
