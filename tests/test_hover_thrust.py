"""Issue 20: the hover thrust learned in flight (offboard/control/hover.py, after PX4's mc_hover_thrust_estimator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control.hover import HoverThrustEstimator

G = 9.80665


def _fly(true_hover: float, hover0: float, seconds: float = 20.0, rate_hz: float = 200.0, noise: float = 1.0,
         seed: int = 0) -> HoverThrustEstimator:
    """A vehicle whose hover thrust is true_hover, its thrust wandering around it; the measured vertical
    acceleration g T / Th - g with white noise of ``noise`` m/s^2."""
    est = HoverThrustEstimator(hover0)
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    for k in range(int(seconds * rate_hz)):
        thrust = true_hover * (1.0 + 0.1 * math.sin(0.5 * k * dt)) + rng.normal(0.0, 0.01)
        acc = G * thrust / true_hover - G + rng.normal(0.0, noise)
        est.predict(dt)
        est.fuse(acc, thrust)
    return est


@pytest.mark.parametrize("scale", [0.8, 1.0, 1.21])
def test_a_wrong_file_costs_a_transient(scale):
    """The file says hover at 0.5; the vehicle hovers at 0.5 / scale (its thrust scale differs by scale)."""
    est = _fly(0.5 / scale, 0.5)
    assert est.hover == pytest.approx(0.5 / scale, rel=0.02)
    assert est.scale() == pytest.approx(1.0 / scale, rel=0.02)
    assert est.fused > 0.9 * 4000


def test_noise_and_garbage_do_not_move_it_far():
    est = _fly(0.5, 0.5, noise=5.0, seed=1)
    assert est.hover == pytest.approx(0.5, rel=0.03)
    before = est.hover
    for bad in (math.nan, math.inf, -math.inf):
        est.fuse(bad, 0.5)
        est.fuse(0.0, bad)
    assert est.hover == before
    for _ in range(50):  # an outlier burst is gated
        est.predict(0.005)
        est.fuse(200.0, 0.5)
    assert 0.1 <= est.hover <= 0.9 and abs(est.hover - before) < 0.05


@pytest.mark.slow
def test_a_vehicle_21_percent_stronger_than_its_file_hovers_within_centimetres(tmp_path):
    """Lockstep through simbridge's stock PX4 loop, x500_autopilot.toml with the limits on, the plant's thrust 21 %
    above the file's (plant.thrust_max_N), (65) off, a 40 s hover; judged on the true flight. Without the
    estimator the same flight sits ~0.19 m high (docs/results/stock-loops.md, "Hover thrust")."""
    import json
    from pathlib import Path

    from offboard.report.truth import true_flight
    from service_procs import Proc, free_port

    root = Path(__file__).resolve().parents[1]
    truth = tmp_path / "truth.csv"
    args = ["--sim", "--lockstep", "--udp", free_port(), "--config", root / "configs/airframes/x500_autopilot.toml",
            "--output", "attitude", "--mission", root / "configs/missions/hover-long.toml", "--out", tmp_path / "run",
            "--no-zenoh", "--set", "plant.thrust_max_N=41.37", "--set", "disturbance.kind=none",
            "--set", "setpoint.limits=true", "--set", "setpoint.hover_thrust_estimator=true",
            f"--sim-args=--truth {truth}"]
    with Proc("offboard", args, tmp_path, "service", timeout_s=500) as svc:
        code = svc.wait()
    assert code == 0, svc.stderr[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    true = true_flight(tmp_path / "run", truth)
    assert s["outcome"] == "tracked" and true["outcome"] == "tracked"
    # learned: the file's 0.59 over 1.21 (0.49; the rotors' thrust curve moves it by ~1 %)
    assert s["hover_thrust"]["learned"] == pytest.approx(s["hover_thrust"]["file"] / 1.21, rel=0.03)
    assert true["rms_10_30"] < 0.05 and true["max_after_settle"] < 0.08
