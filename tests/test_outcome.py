"""Honest outcomes (issue 8): tracked / lost_at_s in summary.json and the tables, and --set end to end through the
command line (simulate, compare, the service with its built-in vehicle, simbridge)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import PAPER, ROOT
from offboard.runlog import format_table, outcome_cell, tracking_outcome
from service_procs import Proc, free_port

T = np.arange(0.0, 20.0, 0.001)


def test_tracked_while_under_the_threshold_after_the_settle_time():
    e = np.where(T < 10.0, 3.0, 0.5)  # a start-up far off, then on the path
    assert tracking_outcome(T, e, 1.0, 10.0) == {"tracked": True, "lost_at_s": None, "max_position_error_m": 0.5}
    e[12345] = 1.0  # reaching the threshold is losing it
    out = tracking_outcome(T, e, 1.0, 10.0)
    assert out["tracked"] is False and out["lost_at_s"] == pytest.approx(12.345) and out["max_position_error_m"] == 1.0
    e[15000] = np.nan  # a NaN is lost too, and the max is of the finite errors
    e[12345] = 0.5
    out = tracking_outcome(T, e, 1.0, 10.0)
    assert out["lost_at_s"] == pytest.approx(15.0) and out["max_position_error_m"] == 0.5
    assert tracking_outcome(T[:5000], e[:5000], 1.0, 10.0)["tracked"] is None, "ended before the settle time"
    assert tracking_outcome(T, np.full(len(T), 0.1), 1.0, 10.0, nonfinite=True)["tracked"] is False


def test_the_start_up_is_lost_past_its_own_bound():
    """[outcome] startup_lost_threshold_m (issue 21, 2026-12-25): before the settle time a run is lost once its error
    reaches the start-up's bound (4 m in paper.toml), however well it ends; the same in the streamed metrics."""
    from offboard.metrics import RunningMetrics

    e = np.where(T < 10.0, 3.0, 0.1)
    e[2500] = 4.0  # 4 m off at 2.5 s, then back on the path
    assert tracking_outcome(T, e, 2.0, 10.0)["tracked"] is True, "without the bound the start-up is not judged"
    out = tracking_outcome(T, e, 2.0, 10.0, startup_lost_m=4.0)
    assert out["tracked"] is False and out["lost_at_s"] == pytest.approx(2.5) and out["max_position_error_m"] == 0.1
    assert tracking_outcome(T, np.where(T < 10.0, 3.99, 0.1), 2.0, 10.0, startup_lost_m=4.0)["tracked"] is True
    short = tracking_outcome(T[:5000], e[:5000], 2.0, 10.0, startup_lost_m=4.0)
    assert short["tracked"] is False and short["lost_at_s"] == pytest.approx(2.5), "lost before the settle time"
    mx = RunningMetrics(30.0, 2.0, 10.0, 0.5, 4.0)
    z = np.zeros((len(T), 3))
    z[:, 0] = e
    for lo in range(0, len(T), 7000):  # chunk by chunk, as a flight streams it
        sl = slice(lo, lo + 7000)
        mx.fold(T[sl], z[sl], z[sl], np.zeros((len(T[sl]), 4), bool), np.zeros((len(T[sl]), 2), int),
                np.zeros(len(T[sl])))
    assert mx.outcome(False) == {"tracked": False, "lost_at_s": pytest.approx(2.5), "max_position_error_m": 0.1}


def test_table_cells():
    assert outcome_cell({"tracked": True, "ran_to_end": True}) == "tracked"  # issue 9: the outcome, not "yes"
    assert outcome_cell({"tracked": False, "lost_at_s": 31.255, "ran_to_end": True}) == "lost at 31.3 s"
    assert outcome_cell({"tracked": None, "ran_to_end": True}) == "not judged"
    assert outcome_cell({"tracked": False, "lost_at_s": None, "nonfinite": True}) == "NO (non-finite)"
    assert outcome_cell({"tracked": True, "ran_to_end": False}) == "tracked (stopped)"


def _cli(args, timeout=300):
    return subprocess.run([sys.executable, "-m", "offboard"] + [str(a) for a in args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def test_simulate_with_set_end_to_end(tmp_path):
    """A plant that cannot carry its weight (15 N < 19.6 N) falls: lost soon after a 1 s settle time."""
    out = tmp_path / "weak"
    proc = _cli(["simulate", "--config", PAPER, "--duration", 3, "--out", out, "--quiet",
                 "--set", "plant.thrust_max_N=15", "--set", "outcome.settle_s=1", "--set", "airframe.name=weak"])
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["ran_to_end"] is True and s["tracked"] is False and 1.0 <= s["lost_at_s"] < 3.0
    assert s["max_position_error_m"] >= 2.0 and s["airframe"] == "weak" and s["mission"] == "paper"
    assert s["outcome"] == "lost" and s["ran_to_end"] is True, "ran to its end, and lost: the outcome says which"
    assert s["overrides"] == ["plant.thrust_max_N=15", "outcome.settle_s=1", "airframe.name=weak"]
    assert s["limits"]["thrust_N"] == 30.0, "the controller's limits: [model] is unchanged"
    c = json.loads((out / "config.json").read_text())
    assert c["plant"]["thrust_max_N"] == 15.0 and c["model"]["thrust_max_N"] == 30.0
    assert c["overrides"] == s["overrides"]
    assert "outcome" in proc.stdout and f"lost at {s['lost_at_s']:.1f} s" in proc.stdout


@pytest.mark.parametrize("args, words", [
    (["simulate", "--set", "plant.mas_kg=2.5"], ["[plant] has no key mas_kg"]),
    (["simulate", "--set", "wind.speed=3"], ["unknown section [wind]"]),
    (["compare", "--set", "model.torque_max_N_m=[50,50]"], ["torque_max_N_m must have 3 entries"]),
    (["--sim", "--no-zenoh", "--set", "plant.mas_kg=2.5"], ["[plant] has no key mas_kg"]),
])
def test_a_bad_set_is_one_clear_line(tmp_path, args, words):
    proc = _cli(args + ["--out", tmp_path / "x"], timeout=120)
    err = proc.stderr.strip()
    assert proc.returncode == 2 and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("error: ") and all(w in err for w in words), err


def test_compare_with_set_tells_who_tracked(tmp_path):
    proc = _cli(["compare", "--config", PAPER, "--duration", 3, "--controllers", "ssnn-appc", "ft-do", "--quiet",
                 "--out", tmp_path, "--set", "plant.thrust_max_N=15", "--set", "outcome.settle_s=1"])
    assert proc.returncode == 0, proc.stderr
    table = (tmp_path / "comparison.md").read_text()
    assert table.startswith("| controller | outcome |")
    for name in ("ssnn-appc", "ft-do"):
        s = json.loads((tmp_path / name / "summary.json").read_text())
        assert s["tracked"] is False and f"| {name} | lost at {s['lost_at_s']:.1f} s |" in table


def test_simbridge_set(tmp_path):
    bad = subprocess.run([sys.executable, "-m", "simbridge", "--set", "noise.position=1", "--timeout", "1"], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "[noise] has no key position" in bad.stderr and "Traceback" not in bad.stderr


def test_the_service_passes_set_to_its_vehicle(tmp_path):
    args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--duration", 2, "--no-zenoh",
            "--out", tmp_path / "run", "--set", "disturbance.kind=none", "--set", "plant.mass_kg=2.1"]
    with Proc("offboard", args, tmp_path, "service", timeout_s=200) as svc:
        code = svc.wait()
    assert code == 0, svc.stderr[-3000:]
    assert "disturbance off" in svc.stderr, "the built-in vehicle was started with the same --set"
    c = json.loads((tmp_path / "run" / "config.json").read_text())
    assert c["plant"]["mass_kg"] == 2.1 and c["model"]["mass_kg"] == 2.0 and c["disturbance"]["kind"] == "none"
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["tracked"] is None and s["overrides"] == ["disturbance.kind=none", "plant.mass_kg=2.1"]
    assert "outcome" in svc.stdout and "not judged" in svc.stdout


def test_table_header_says_outcome():
    s = {"controller": "x", "tracked": True, "ran_to_end": True, "nonfinite": False,
         "rms_position_m": {"10-30": 0.02, "40-60": 0.01}, "max_abs_position_error_m": {"after_30": 0.03},
         "rms_attitude_rad": {"10-60": 0.002}, "envelope_violations": 0, "saturation_fraction": 0.01,
         "neurons": {k: {"initial": 21, "final": 5, "min": 4, "max": 30} for k in ("position", "attitude")},
         "step_time_us": {"median": 13.0, "p99": 20.0}}
    lines = format_table([s]).splitlines()
    assert lines[0].split()[:2] == ["controller", "outcome"] and lines[1].split()[:2] == ["x", "tracked"]


@pytest.mark.slow
def test_a_heavier_plant_is_lost_after_the_jump(tmp_path):
    """The issue's figure: --set plant.mass_kg=2.5 on the paper config loses the path soon after the t = 30 s jump
    (thrust 30 N against 2.5 kg (g + 3 m/s^2) = 32 N). Measured: lost at 31.255 s, with the paper's envelope law
    (the containment and torque floor off; paper.toml's own, on, loses it later: docs/results/stress-simplex.md
    section 8)."""
    out = tmp_path / "heavy"
    proc = _cli(["simulate", "--config", PAPER, "--duration", 35, "--out", out, "--quiet",
                 "--set", "plant.mass_kg=2.5", "--set", "envelope.contain_ratio=0",
                 "--set", "envelope.saturated_floor_m=0", "--set", "controller.saturation_allocation=direction"],
                timeout=600)
    assert proc.returncode == 0, proc.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["ran_to_end"] is True and s["nonfinite"] is False, "ran_to_end (once completed) keeps its meaning"
    assert s["tracked"] is False and 30.5 < s["lost_at_s"] < 32.5, s["lost_at_s"]
    assert s["rms_position_m"]["10-30"] < 0.1, "it tracked until the jump"


def test_a_flight_the_service_calls_lost_has_the_outcome_lost():
    """The service's own verdict (a vehicle lost on the link, disarmed or crashed in flight) replaces `tracked` in
    summary.json; `outcome` must follow it, not the error norm of the steps recorded before the loss."""
    import dataclasses

    from offboard.config import load_config
    from offboard.runlog import summarize
    from offboard.sim import run_simulation

    res = run_simulation(load_config(PAPER), "none", 0.2, progress=False)
    assert summarize(res)["outcome"] is None, "0.2 s: before the settle time, not judged"
    lost = summarize(dataclasses.replace(res, extra={"tracked": False, "lost_at_s": 0.2}))
    assert lost["outcome"] == "lost" and lost["tracked"] is False and lost["lost_at_s"] == 0.2
