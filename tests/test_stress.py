"""A subset of the stress matrix of issues 9 and 21 (bench/stress.py has the whole of it, docs/results/stress.md shows it): short
runs where the stress bites early. With the supervisor off the APPC controllers are lost (with the paper's envelope
law: ``PAPER_LAW``); with it on (the supervisor
and, for the APPC controllers, the Simplex switch: issue 21) no run ends lost, and every setpoint stays finite and
within the limits (4). Outcomes are issue 21's: lost at 2 m, hand-over at 1.5 m."""

import json
import subprocess
import sys

import pytest

from conftest import PAPER, ROOT

sys.path.insert(0, str(ROOT / "bench"))
import stress  # noqa: E402  (bench/stress.py: the matrix's stresses and its per-run check)


# the paper's envelope law: the containment and the torque floor off (paper.toml has them on: with them these
# stresses are no longer lost without a supervisor, docs/results/stress-simplex.md section 8), so that the
# supervisor's own protection of a run that would be lost is what is tested here
# (and the Simplex's every trigger and the 60 deg tilt hand-over those mechanics were measured with:
# docs/results/stress-simplex.md section 9), and (4)'s clipping of the thrust vector along its direction
# (paper.toml allocates it PX4's way: section 10)
PAPER_LAW = ("envelope.contain_ratio=0", "envelope.saturated_floor_m=0", "simplex.triggers=all",
             "supervisor.max_tilt_rad=1.0471975511965976", "controller.saturation_allocation=direction")


def _cell(name, controller, supervised, duration_s, frame="paper"):
    r = stress.run_cell(name, controller, supervised, duration_s, frame, extra=PAPER_LAW)
    assert r["setpoints_sane"] and not r["nonfinite"], r
    return r


def test_a_heavier_plant_is_lost_without_the_supervisor_and_not_with_it():
    """Plant mass +25 % at 30 N (the thrust-limited cell: about 32 N needed at the peaks of d_z): lost (2 m) at
    31.6 s after the t = 30 s jump. Supervised, the run is never lost: the Simplex and the re-opened envelopes hold
    the error under the 1.5 m hand-over until 35 s or hand over before the 2 m loss; and the steps outside the
    un-widened envelope are counted too (never fewer than outside the widened one)."""
    off = _cell("heavy", "ssnn-appc", False, 35.0)
    assert off["outcome"] == "lost" and 30.5 < off["lost_at_s"] < 32.5, off
    assert off["envelope_violations_unwidened"] == off["envelope_violations"], "nothing widens without a supervisor"
    on = _cell("heavy", "ssnn-appc", True, 35.0)
    assert on["outcome"] in ("degraded", "handed_over") and on["lost_at_s"] is None, on
    assert on["max_position_error_m"] < 2.0
    assert on["envelope_violations_unwidened"] >= on["envelope_violations"]
    if on["outcome"] == "degraded":
        assert on["recoveries"] > 0 or on["safety_s"] > 0


def test_the_simplex_never_switches_on_the_nominal_paper_run():
    """Supervisor and Simplex on, the paper's run past its t = 30 s jump: no switch, tracked, the paper's figure."""
    on = _cell("nominal", "ssnn-appc", True, 40.0)
    assert on["outcome"] == "tracked" and on["safety_s"] == 0 and on["safety_switches"] == [], on
    assert on["rms_position_m"]["10-30"] == pytest.approx(0.0222, abs=5e-5)


@pytest.mark.parametrize("controller", ["ssnn-appc", "rbf", "none", "ft-do", "px4-pos"])
def test_no_controller_is_lost_with_the_supervisor_on(controller):
    """Plant inertia x2 with 40 N m: the stress of ours that bites soonest (ssnn-appc tips over within 2 s)."""
    on = _cell("inertia-x2", controller, True, 12.0)
    assert on["outcome"] in ("tracked", "degraded", "handed_over"), on
    if on["outcome"] == "handed_over":
        assert on["handover_reason"].split(":")[0] in ("tilt", "geofence", "position_error", "setpoint")


def test_the_heavy_start_is_lost_without_the_supervisor():
    """Lost in the start-up, where it is (measured: 2.39 s, the error past [outcome] startup_lost_threshold_m = 4 m),
    not at the 10 s the start-up's end used to judge it (then it read lost at 10.0 s, and paper.toml's law,
    which comes back from 18 m off, read degraded)."""
    off = _cell("inertia-x2", "ssnn-appc", False, 12.0)
    assert off["outcome"] == "lost" and 1.0 < off["lost_at_s"] < 5.0, off
    shipped = stress.run_cell("inertia-x2", "ssnn-appc", False, 12.0, "paper")
    assert shipped["outcome"] == "lost" and shipped["lost_at_s"] < 5.0, shipped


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


def test_an_airframe_file_is_not_lost_where_it_would_be():
    """The same kind of stress on the x500 file: inertia x2, torques /2, figure8. Lost without the supervisor
    (docs/results/stress.md, the per-airframe matrix); with it and the Simplex not lost (degraded or handed over before the 2 m)."""
    off = _cell("inertia-x2", "ssnn-appc", False, 34.0, "x500")
    assert off["outcome"] == "lost" and 30.0 < off["lost_at_s"] < 34.0, off
    on = _cell("inertia-x2", "ssnn-appc", True, 34.0, "x500")
    assert on["outcome"] in ("degraded", "handed_over") and on["lost_at_s"] is None, on


def test_as_shipped_the_supervisor_hands_over_no_run_the_appc_flies_and_the_thrust_dip_is_flown():
    """paper.toml as it ships (the containment; [simplex] triggers "flight"; [supervisor] 90 deg; [controller]
    saturation_allocation "px4"), supervisor and Simplex on (docs/results/stress-simplex.md sections 9 and 10).
    Disturbance x2 flies above 60 deg for ~5 s at 0.43 m of error: under the old 60 deg rule and tilt triggers it
    was handed over at 32.4-33.4 s; now it is flown, degraded, with no switch. The thrust dip, with the thrust
    vector allocated PX4's way at saturation, is flown alone and supervised with no switch (measured: 0.92 / 0.90 m;
    ft-do alone 1.05 m)."""
    x2 = stress.run_cell("disturbance-x2", "ssnn-appc", True, 40.0, "paper")
    assert x2["outcome"] == "degraded" and x2["safety_switches"] == [] and x2["max_position_error_m"] < 1.0, x2
    for supervised in (False, True):
        dip = stress.run_cell("thrust-dip", "ssnn-appc", supervised, 45.0, "paper")
        assert dip["setpoints_sane"] and dip["outcome"] == "degraded" and dip["lost_at_s"] is None, dip
        assert dip["max_position_error_m"] < 1.0 and dip["handed_over_at_s"] is None, dip
        assert not dip["safety_switches"], dip["safety_switches"]


def test_with_the_papers_clipping_the_dip_is_lost_alone_and_the_simplex_saves_it():
    """[controller] saturation_allocation = "direction" ((4) clips (38)'s vector along its direction, as the
    paper): the dip is lost alone (36.4 s: the vehicle rolls to 81 deg at full thrust), and supervised the Simplex
    switches to px4-pos on the error and the run is flown, degraded (measured: max 1.28 m, px4-pos 3.7 s)."""
    clip = ("controller.saturation_allocation=direction",)
    alone = stress.run_cell("thrust-dip", "ssnn-appc", False, 45.0, "paper", extra=clip)
    assert alone["outcome"] == "lost", alone
    dip = stress.run_cell("thrust-dip", "ssnn-appc", True, 45.0, "paper", extra=clip)
    assert dip["setpoints_sane"] and dip["outcome"] == "degraded" and dip["lost_at_s"] is None, dip
    assert dip["safety_switches"] and dip["safety_switches"][0]["reasons"] == ["error"], dip["safety_switches"]
    assert dip["max_position_error_m"] < 2.0 and dip["handed_over_at_s"] is None, dip
