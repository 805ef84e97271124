"""After the t = 30 s jump of (65) through PX4's stock loop (docs/results/stock-loops.md "After the jump"): the
translational disturbance observed and fed forward into (47)'s u_p (offboard/control/accel_observer.py, on in
x500_autopilot.toml and sih_autopilot.toml) is what takes figure8 from ~0.5 m to a few cm after the jump."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from offboard.config import load_config
from offboard.control.accel_observer import AccelerationObserver
from offboard.sim import run_simulation

ROOT = Path(__file__).resolve().parents[1]
X500_AP = ROOT / "configs" / "airframes" / "x500_autopilot.toml"
# OURS: figure8 to 38 s, noise off; the window 33-38 s is past the jump's first transient. Measured offline at
# this window (the same flights to 54 s, controller.csv): attitude 0.054 m with the file's observer (5 rad/s),
# 0.523 m without; rates 0.057 m with it, 0.535 m without. The bound is 2.6x the worst measured with it, and 3.5x
# below the best measured without.
DURATION_S, WINDOW_S = 38.0, (33.0, 38.0)
BOUND_M = 0.15


def _window_rms(res) -> float:
    t = np.asarray(res.time_s)
    w = (t >= WINDOW_S[0]) & (t < WINDOW_S[1])
    e = np.linalg.norm(np.asarray(res.position_error_m)[w], axis=1)
    return float(np.sqrt(np.mean(e * e)))


@pytest.mark.parametrize("output", ["attitude", "rates"])
def test_figure8_after_the_jump_through_px4s_stock_loop_is_within_centimetres(output):
    cfg = load_config(X500_AP, overrides=["noise.profile=none", "scenario.mission=figure8",
                                          "simbridge.personality=px4", "simbridge.inner_loop=stock",
                                          f"scenario.output={output}"])
    assert cfg.controller.observer_bandwidth_rad_s > 0  # the file ships it on
    res = run_simulation(cfg, "ssnn-appc", duration_s=DURATION_S, progress=False)
    assert res.completed
    assert _window_rms(res) < BOUND_M


def test_the_observer_finds_a_moving_disturbance_from_velocity_attitude_and_thrust():
    """On the model it assumes (v_dot = tau_f / m b_3 - g e_z + d) with (65)'s post-jump d_v and a tilted, moving
    thrust vector, hat d converges to d; with the lead, hat d + T d hat d/dt to d(t + T) to first order."""
    m, g, dt, lead = 2.0, 9.8, 0.001, 0.25
    obs = AccelerationObserver(10.0, lead, m, g)

    def d_of(t):
        return np.array([6 * math.sin(0.4 * t) * math.cos(0.4 * t), 6 * math.cos(0.2 * t) * math.sin(0.4 * t),
                         6 * math.sin(0.4 * t) * math.cos(0.4 * t)])

    v = np.array([0.3, -0.2, 0.1])
    errs, pred_errs = [], []
    for k in range(6000):
        t = 30.0 + k * dt
        eul = np.array([0.2 * math.sin(1.3 * t), -0.15 * math.cos(0.7 * t), 0.1])
        thrust = m * g * (1.0 + 0.1 * math.sin(2.0 * t))
        ff = obs.step(dt, v, eul, thrust)
        if k > 3000:
            errs.append(np.abs(obs.z[1] - d_of(t)).max())
            pred_errs.append(np.abs(ff - d_of(t + lead)).max())
        cf, sf, ct, st, cp, sp = (math.cos(eul[0]), math.sin(eul[0]), math.cos(eul[1]), math.sin(eul[1]),
                                  math.cos(eul[2]), math.sin(eul[2]))
        b3 = np.array([cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf])
        v = v + dt * (thrust / m * b3 - np.array([0.0, 0.0, g]) + d_of(t))
    # measured 0.057 and 0.26 m/s^2 (of a d_v up to 6): a third-order observer's error on a moving d, and the
    # first-order prediction's on d's curvature over 0.25 s
    assert max(errs) < 0.1
    assert max(pred_errs) < 0.4


def test_off_by_default():
    cfg = load_config(ROOT / "configs" / "paper.toml")
    assert cfg.controller.observer_bandwidth_rad_s == 0.0
