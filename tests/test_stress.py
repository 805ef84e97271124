"""A subset of issue 9's stress matrix (bench/stress.py has the whole of it, the README shows it): short runs where
the stress bites early. With the supervisor off the APPC controllers are lost; with it on no run ends lost, and
every setpoint stays finite and within the limits (4)."""

import json
import subprocess
import sys

import pytest

from conftest import PAPER, ROOT

sys.path.insert(0, str(ROOT / "bench"))
import stress  # noqa: E402  (bench/stress.py: the matrix's stresses and its per-run check)


def _cell(name, controller, supervised, duration_s):
    r = stress.run_cell(name, controller, supervised, duration_s)
    assert r["setpoints_sane"] and not r["nonfinite"], r
    return r


def test_a_heavier_plant_is_lost_without_the_supervisor_and_recovered_with_it():
    """Plant mass +25 % at 30 N: lost at 31.3 s after the t = 30 s jump; the supervisor re-opens the envelopes
    instead, and the vehicle is still within 1 m of the path at 35 s (measured: 0.44 m, handed over at 37.0 s on
    position error when flown on)."""
    off = _cell("heavy", "ssnn-appc", False, 35.0)
    assert off["outcome"] == "lost" and 30.5 < off["lost_at_s"] < 32.0, off
    on = _cell("heavy", "ssnn-appc", True, 35.0)
    assert on["outcome"] == "recovered" and on["tracked"] is True and on["recoveries"] > 0, on
    assert on["recoveries_per_axis"]["z"] > 0 and on["handed_over_at_s"] is None


@pytest.mark.parametrize("controller", ["ssnn-appc", "rbf", "none", "ft-do", "px4-pos"])
def test_no_controller_is_lost_with_the_supervisor_on(controller):
    """Plant inertia x2 with 40 N m: the stress of ours that bites soonest (ssnn-appc tips over within 2 s)."""
    on = _cell("inertia-x2", controller, True, 12.0)
    assert on["outcome"] in ("tracked", "recovered", "handed_over"), on
    if on["outcome"] == "handed_over":
        assert on["handover_reason"].split(":")[0] in ("tilt", "geofence", "position_error", "setpoint")


def test_the_heavy_start_is_lost_without_the_supervisor():
    off = _cell("inertia-x2", "ssnn-appc", False, 12.0)
    assert off["outcome"] == "lost" and off["lost_at_s"] == pytest.approx(10.0), off


def test_simulate_records_the_hand_over(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "offboard", "simulate", "--config", str(PAPER), "--duration", "3",
                           "--quiet", "--out", str(out), "--set", "plant.inertia_kg_m2=[2.5,2.5,5.0]",
                           "--set", "model.torque_max_N_m=[40,40,80]", "--set", "supervisor.enabled=true"],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["outcome"] == "handed_over" and s["supervisor"] is True and 1.0 < s["handed_over_at_s"] < 2.5
    assert s["handover_reason"].startswith("tilt:") and s["ran_to_end"] is True and not s["nonfinite"]
    assert s["stop_reason"].startswith("handed over to the autopilot") and s["simulated_s"] < 2.5
    assert sum(s["recoveries_per_axis"].values()) == s["recoveries"]
    assert f"handed over at {s['handed_over_at_s']:.1f} s (tilt)" in proc.stdout


def test_an_airframe_file_hands_over_where_it_would_be_lost():
    """The same kind of stress on the x500 file (supervisor on by default there): inertia x2, torques /2, figure8.
    Lost at 30.9 s without the supervisor; handed over on tilt at 30.6 s with it (README per-airframe matrix)."""
    off = stress.run_cell("inertia-x2", "ssnn-appc", False, 32.0, frame="x500")
    assert off["outcome"] == "lost" and 30.0 < off["lost_at_s"] < 32.0, off
    on = stress.run_cell("inertia-x2", "ssnn-appc", True, 32.0, frame="x500")
    assert on["outcome"] == "handed_over" and on["handover_reason"].startswith("tilt"), on
    assert on["setpoints_sane"] and not on["nonfinite"]
