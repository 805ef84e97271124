"""The Simplex safety controllers ([simplex] safety_controller, safety_observer_bandwidth_rad_s;
offboard/control/simplex.py): the registry builds each, and on the paper frame's wind step (15 N for 5 s at 35 s,
bench/stress.py "wind-step") the switch to ft-do, or to px4-pos with the disturbance observer, and back keeps the
flight within 2 m, where px4-pos as it ships (PX4's stock loop alone) is handed over."""

from __future__ import annotations

from pathlib import Path

import pytest

from offboard.config import load_config

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper.toml"
WIND = ["disturbance.step_force_N=[15.0,0.0,0.0]", "disturbance.step_start_s=35", "disturbance.step_duration_s=5"]
ON = ["supervisor.enabled=true", "simplex.enabled=true"]
# the paper's envelope law (paper.toml's containment and torque floor off): with them the APPC flies the wind step
# itself and no safety controller is needed (docs/results/stress-simplex.md section 8); here the safety controllers
# are what is measured
PAPER_LAW = ["envelope.contain_ratio=0", "envelope.saturated_floor_m=0", "simplex.triggers=all",
             "controller.saturation_allocation=direction"]


def test_the_registry_builds_the_configured_safety_controller():
    from offboard.control.registry import make_controller

    for name, cls in (("ft-do", "FiniteTimeDOController"), ("px4-pos", "PX4PositionController")):
        ctrl = make_controller("ssnn-appc", load_config(PAPER, ON + [f"simplex.safety_controller={name}"]))
        assert type(ctrl.safety).__name__ == cls and ctrl.name == "ssnn-appc"
    with pytest.raises(Exception):
        load_config(PAPER, ON + ["simplex.safety_controller=rbf"])


def test_the_registry_gives_the_observer_to_px4_pos_only():
    from offboard.control.registry import make_controller

    observed = ["simplex.safety_observer_bandwidth_rad_s=5"]
    assert make_controller("ssnn-appc", load_config(PAPER, ON)).observer is None  # off by default
    assert make_controller("ssnn-appc", load_config(PAPER, ON + observed)).observer is not None
    assert make_controller("ssnn-appc", load_config(PAPER, ON + observed + ["simplex.safety_controller=ft-do"])
                           ).observer is None
    for bad in ("-1", "nan", "1000"):
        with pytest.raises(Exception, match="safety_observer_bandwidth_rad_s"):
            load_config(PAPER, ON + [f"simplex.safety_observer_bandwidth_rad_s={bad}"])


@pytest.mark.parametrize("safety", ["ft-do", "px4-pos observed", "px4-pos"])
def test_the_wind_step_with_each_safety_controller(safety):
    """Measured to 60 s (bench/stress.py, docs/results/stress-simplex.md section 5): ft-do from 35.0 s for 2.8 s,
    degraded, max 0.73 m; px4-pos with the observer (safety_observer_bandwidth_rad_s 5) from 35.0 s for 2.9 s,
    degraded, max 1.48 m, back under SSNN-APPC (0.113 m RMS 40-60 s); px4-pos as it ships (PX4's stock loop, the
    observer off) from 35.0 s, handed over at 35.8 s (1.5 m). Flown to 42 s here."""
    from offboard.runlog import summarize
    from offboard.sim import run_simulation

    name, _, observed = safety.partition(" ")
    sets = [f"simplex.safety_controller={name}"] + (["simplex.safety_observer_bandwidth_rad_s=5"] if observed else [])
    cfg = load_config(PAPER, ["noise.profile=none"] + WIND + ON + PAPER_LAW + sets)
    s = summarize(run_simulation(cfg, "ssnn-appc", 42.0, progress=False))
    sw = s["safety_switches"]
    assert sw and 35.0 <= sw[0]["at_s"] < 36.0, sw
    if name == "px4-pos" and not observed:
        assert s["outcome"] == "handed_over" and s["handed_over_at_s"] < 37.0, s
    else:
        bound = 1.0 if name == "ft-do" else 2.0
        assert s["outcome"] == "degraded" and s["max_position_error_m"] < bound and sw[-1]["back_at_s"] is not None, s
