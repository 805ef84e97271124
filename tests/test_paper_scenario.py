"""Acceptance: `python -m offboard simulate --config configs/paper.toml` (60 s, SSNN-APPC), run as a user runs it,
meets the issue's figures; `report` draws the figures from its run folder."""

import json
import subprocess
import sys

import pytest

from conftest import PAPER, ROOT


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    proc = subprocess.run([sys.executable, "-m", "offboard", "simulate", "--config", str(PAPER), "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return out, proc, json.loads((out / "summary.json").read_text())


def test_summary_meets_the_issue(paper_run):
    out, proc, s = paper_run
    assert s["controller"] == "ssnn-appc" and s["duration_s"] == 60.0 and s["dt_s"] == 0.001
    assert s["ran_to_end"] is True and s["nonfinite"] is False
    assert s["envelope_violations"] == 0
    assert s["saturation_fraction"] > 0
    assert s["rms_position_m"]["10-30"] <= 0.05 and s["rms_position_m"]["40-60"] <= 0.05
    assert s["rms_attitude_rad"]["10-60"] <= 0.01
    for net in ("position", "attitude"):
        n = s["neurons"][net]
        assert n["initial"] == 21
        assert n["min"] != n["max"], "the structure changed during the flight"
        assert n["final"] < 21
        assert n["max"] <= 30 and n["min"] >= 3, "within the configured cap and floor"
    assert s["step_time_us"]["median"] > 0 and s["step_time_us"]["p99"] >= s["step_time_us"]["median"]
    assert "ssnn-appc" in proc.stdout and "RMS pos 10-30" in proc.stdout  # the short table


def test_the_paper_run_is_tracked_with_the_figures_of_before(paper_run):
    """Issue 8: the new knobs' defaults leave the paper run as it was (0.0222 / 0.0162 m, 0 violations, 21 -> 5
    neurons, measured before the knobs existed) and it is reported tracked."""
    _, proc, s = paper_run
    assert s["tracked"] is True and s["lost_at_s"] is None and s["max_position_error_m"] < 1.0
    assert s["mission"] == "paper" and s["airframe"] == "paper" and s["overrides"] == []
    assert s["rms_position_m"]["10-30"] == pytest.approx(0.02218321661119639, rel=1e-6)
    assert s["rms_position_m"]["40-60"] == pytest.approx(0.01615260428002986, rel=1e-6)
    assert s["envelope_violations"] == 0
    assert s["neurons"]["position"]["final"] == 5 and s["neurons"]["attitude"]["final"] == 5
    assert proc.stdout.split()[1] == "outcome" and "ssnn-appc   tracked" in proc.stdout
    assert s["outcome"] == "tracked" and s["supervisor"] is False and s["recoveries"] == 0


def test_run_folder_contents(paper_run):
    out, _, s = paper_run
    header = (out / "controller.csv").open().readline().strip().split(",")
    from offboard.sim import LOG_COLUMNS

    assert header == LOG_COLUMNS
    rows = sum(1 for _ in (out / "controller.csv").open()) - 1
    assert rows == 6000  # 60 s at the 100 Hz log decimation
    assert json.loads((out / "config.json").read_text())["model"]["thrust_max_N"] == s["limits"]["thrust_N"]


def test_report_draws_figures(paper_run, tmp_path):
    out, _, _ = paper_run
    proc = subprocess.run([sys.executable, "-m", "offboard", "report", str(out), "--out", str(tmp_path)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    for n in range(5, 13):
        files = list(tmp_path.glob(f"fig{n:02d}_*.png"))
        assert files and files[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_errors_are_clear(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[model]\nmass_kg = 2\n")
    proc = subprocess.run([sys.executable, "-m", "offboard", "simulate", "--config", str(bad), "--out",
                           str(tmp_path / "o")], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "error:" in proc.stderr and "missing" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "offboard", "simulate", "--help"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0 and "--controller" in proc.stdout and "ft-do" in proc.stdout
