"""ft-do as the Simplex safety controller ([simplex] safety_controller = "ft-do"; offboard/control/simplex.py): the
registry builds it, and on the paper frame's wind step (15 N for 5 s at 35 s, bench/stress.py "wind-step") the
switch to ft-do and back keeps the flight within 2 m where px4-pos as the safety controller is handed over."""

from __future__ import annotations

from pathlib import Path

import pytest

from offboard.config import load_config

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper.toml"
WIND = ["disturbance.step_force_N=[15.0,0.0,0.0]", "disturbance.step_start_s=35", "disturbance.step_duration_s=5"]
ON = ["supervisor.enabled=true", "simplex.enabled=true"]


def test_the_registry_builds_the_configured_safety_controller():
    from offboard.control.registry import make_controller

    for name, cls in (("ft-do", "FiniteTimeDOController"), ("px4-pos", "PX4PositionController")):
        ctrl = make_controller("ssnn-appc", load_config(PAPER, ON + [f"simplex.safety_controller={name}"]))
        assert type(ctrl.safety).__name__ == cls and ctrl.name == "ssnn-appc"
    with pytest.raises(Exception):
        load_config(PAPER, ON + ["simplex.safety_controller=rbf"])


@pytest.mark.parametrize("safety", ["ft-do", "px4-pos"])
def test_the_wind_step_with_each_safety_controller(safety):
    """Measured to 60 s (bench/stress.py): ft-do from 35.0 s for 2.8 s, degraded, max 0.73 m; px4-pos from 35.0 s,
    handed over at 35.8 s (1.5 m). Flown to 42 s here."""
    from offboard.runlog import summarize
    from offboard.sim import run_simulation

    cfg = load_config(PAPER, ["noise.profile=none"] + WIND + ON + [f"simplex.safety_controller={safety}"])
    s = summarize(run_simulation(cfg, "ssnn-appc", 42.0, progress=False))
    sw = s["safety_switches"]
    assert sw and 35.0 <= sw[0]["at_s"] < 36.0, sw
    if safety == "ft-do":
        assert s["outcome"] == "degraded" and s["max_position_error_m"] < 1.0 and sw[-1]["back_at_s"] is not None, s
    else:
        assert s["outcome"] == "handed_over" and s["handed_over_at_s"] < 37.0, s
