"""The follow monitor's math (issue 23, item 5; offboard/control/follow.py), offline: a vehicle that follows the
first-order loop is never flagged, whatever it is sent, sensor noise included; one that holds still while it is
sent attitudes is flagged once the gap has lasted the persistence time; a glitch shorter than that is not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control.follow import MAX_JUDGED_GAP_S, FollowMonitor

DT = 0.001
TAU = (0.25, 0.25, 0.357)
TOL = (0.1, 0.1, 0.2)


def _monitor(**kw):
    return FollowMonitor(TAU, TOL, persistence_s=0.3, leak_s=1.0, arm_after_s=kw.pop("arm_after_s", 0.0),
                         wrap_yaw=True, **kw)


def _setpoint(t):
    """Roll/pitch up to 0.3 rad moving at up to 1.5 rad/s, yaw turning through +-pi (the wrap)."""
    return (0.3 * math.sin(5.0 * t), 0.2 * math.sin(3.0 * t + 1.0), math.pi * math.sin(0.5 * t))


def test_a_first_order_vehicle_with_noise_is_never_flagged():
    rng = np.random.default_rng(1)
    m = _monitor()
    y = np.array(_setpoint(0.0))
    u = y.copy()
    for k in range(20000):
        t = k * DT
        y += DT * (u - y) / np.array(TAU)
        noisy = y + rng.normal(0.0, 0.01, 3)
        noisy[2] = (noisy[2] + math.pi) % (2 * math.pi) - math.pi  # the measured yaw is wrapped
        assert m.step(t, u, noisy) is None, (t, m.residual)
        u = np.array(_setpoint(t))
    assert max(m.peak) < 0.06, m.peak


@pytest.mark.parametrize("axis", [0, 1])
def test_a_vehicle_that_holds_still_is_flagged_after_the_persistence_time(axis):
    m = _monitor()
    y = np.zeros(3)
    fired = None
    for k in range(5000):
        t = k * DT
        u = np.zeros(3)
        if t >= 1.0:
            u[axis] = 0.3  # sent 0.3 rad from t = 1 s; the vehicle stays level (attitude P = 0)
        v = m.step(t, u, y)
        if v is not None:
            fired = v
            break
    assert fired is not None and fired.axis == axis
    # r = 0.3 (1 - exp(-t (1/tau + 1/leak))) tau-ish: past 0.1 rad within ~0.1 s, then 0.3 s of persistence
    assert 1.3 <= fired.t_s <= 1.6 and fired.since_s < 1.2, fired


def test_a_glitch_shorter_than_the_persistence_is_not_flagged_and_arming_waits():
    m = _monitor(arm_after_s=1.0)
    for k in range(3000):
        t = k * DT
        y = np.zeros(3)
        if 0.5 <= t < 0.9 or 2.0 <= t < 2.2:  # before arming: 0.4 s off; armed: 0.2 s off, under 0.3 s
            y[0] = 0.5
        assert m.step(t, np.zeros(3), y) is None, t


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError):
        FollowMonitor((0.25, 0.0, 0.3), TOL, 0.3, 1.0)
    with pytest.raises(ValueError):
        FollowMonitor(TAU, TOL, 0.0, 1.0)


def test_a_vehicle_fighting_a_disturbance_is_not_flagged_one_that_does_not_turn_is():
    """effort_fraction: off its model by 0.2 rad for a second either way; counted only while it does not turn
    towards the setpoint at half the loop's rate (the paper's t = 30 s jump against a zeroed attitude gain)."""
    for turning, flagged in ((True, False), (False, True)):
        m = FollowMonitor(TAU, TOL, 0.2, 1.0, 0.0, wrap_yaw=True, effort_fraction=0.5)
        fired = None
        for k in range(3000):
            t = k * DT
            y = np.array([0.2 if 1.0 <= t < 2.0 else 0.0, 0.0, 0.0])  # pushed 0.2 rad off a level setpoint
            rate = np.array([-0.2 / TAU[0] if turning and 1.0 <= t < 2.0 else 0.0, 0.0, 0.0])
            fired = fired or m.step(t, np.zeros(3), y, rate)
        assert (fired is not None) == flagged, (turning, fired)


def test_a_starved_loops_gaps_are_not_judged():
    """Steps more than MAX_JUDGED_GAP_S apart (a starved service loop) count no excess, however long the vehicle
    holds still; the same vehicle seen at a healthy rate is flagged (the test can fail)."""
    for gap, flagged in ((2.0 * MAX_JUDGED_GAP_S, False), (0.005, True)):
        m = _monitor()
        fired = None
        for k in range(int(3.0 / gap)):
            t = k * gap
            fired = fired or m.step(t, (0.3 if t >= 1.0 else 0.0, 0.0, 0.0), np.zeros(3))
        assert (fired is not None) == flagged, (gap, fired, m.residual)


def test_a_vehicle_ahead_of_the_model_is_following_not_flagged():
    """A working loop near its limits can run ahead of the first-order model, past its setpoint (after the jump, in
    real time: roll 0.70 rad against 0.68 sent and 0.58 modelled). Its residual is as large as a frozen vehicle's,
    but it is on the setpoint's side of the model: not counted. The same residual behind the model is counted."""
    for faster, flagged in ((True, False), (False, True)):
        m = _monitor(effort_fraction=0.1)
        y, w = np.zeros(3), np.zeros(3)
        fired = None
        for k in range(3000):
            t = k * DT
            u = np.array([0.6 * min(t, 1.0), 0.0, 0.0])  # a ramp to 0.6 rad over 1 s
            if faster:  # ahead of the ramp, then overshooting it: a loop 5 times faster than modelled, with lead
                w[0] = (u[0] + 0.05 - y[0]) / (TAU[0] / 5.0)
            y[0] += DT * w[0]
            v = m.step(t, u, y, w)
            fired = fired or v
        assert (fired is not None) is flagged, (faster, fired, m.peak)
        assert m.peak[0] > TOL[0], m.peak  # both went past the tolerance


def test_a_vehicle_past_its_setpoint_beyond_the_model_is_not_behind_it():
    """Past its setpoint by more than the model trails it, the vehicle is farther from the setpoint than the model
    is, but on the other side: ahead of the model, not behind it (real time beside two CPU-bound processes, after the
    jump: roll 0.58-0.68 rad, sent 0.52-0.61 and rising, the vehicle still turning away from it at 0.2-0.7 rad/s; a
    0.13 rad residual for 0.25 s once switched a normal flight to body rates, which then lost it). Only a vehicle on
    the model's side of the setpoint, and farther, is behind: the frozen one of the tests above."""
    m = _monitor(effort_fraction=0.1)
    y, w = np.zeros(3), np.zeros(3)
    counted_before = 0  # steps that the rule without the side (|u - y| > |u - m| alone) would have counted
    for k in range(2500):
        t = k * DT
        u = np.array([0.4 * t, 0.0, 0.0])  # a setpoint rising at 0.4 rad/s
        y_next = 0.4 * t + 0.08 * min(1.0, t / 0.5)  # the vehicle ahead of it by up to 0.08 rad
        w[0] = (y_next - y[0]) / DT if k else 0.0
        y[0] = y_next
        v = m.step(t, u, y, w)
        assert v is None, (t, v, m.residual)
        r = m.residual[0]
        if abs(r) > TOL[0] and abs(u[0] - y[0]) > abs(u[0] - m.model[0]):
            counted_before += 1
    assert counted_before * DT > 0.3 + 1.0, counted_before  # the old rule: past the 0.3 s persistence, for > 1 s


def test_the_guard_judges_the_thrust_direction_at_the_measured_heading():
    """The service's guard (offboard/service/following.py), attitude output, x500_autopilot.toml's [follow]: a vehicle
    that points its thrust where it was sent while its yaw is still 0.25 rad off flies other roll and pitch angles
    (sent 0.58 / -0.56 rad at yaw 0; flown 0.70 / -0.39 at yaw -0.25, in real time after the jump, where PX4's loop
    turns the thrust direction first). It follows; compared angle for angle it was 0.12 rad "behind" for 0.25 s, a
    false alarm that switched the flight to body rates and had it handed over on tilt. A vehicle that holds still
    while it is sent a tilt is still flagged."""
    from offboard.config import load_config
    from offboard.control.types import ControlOutput, VehicleState
    from offboard.model.frames import tilt_at_heading
    from offboard.service.following import FollowGuard
    from offboard.service.setpoints import OutputMode

    from pathlib import Path

    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "airframes" / "x500_autopilot.toml",
                      ["follow.arm_after_s=0"]).follow
    sent = np.array([0.58, -0.56, 0.0])
    phi, theta = tilt_at_heading(*sent, -0.25)
    for flown, flagged in (((phi, theta, -0.25), False), ((0.0, 0.0, 0.0), True)):
        guard = FollowGuard(cfg, OutputMode.ATTITUDE)
        out = ControlOutput()
        out.desired_euler_rad = sent.copy()
        state = VehicleState(euler_rad=np.array(flown), euler_rate_rad_s=np.zeros(3))
        actions = [guard.step(k * 0.005, state, out) for k in range(400)]  # 2 s at 200 Hz
        assert any(a is not None for a in actions) is flagged, (flown, guard.events)
