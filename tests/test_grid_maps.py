"""bench/grid_maps.py: the counts and the letters of issue 20's grid tables come from the sweep's results.csv as written."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import grid_maps  # noqa: E402

FIELDS = ["controller", "simbridge.personality", "scenario.output", "scenario.mission", "simbridge.rate_gain_scale",
          "plant.motor_time_constant_s", "plant.thrust_max_N", "outcome", "handed_over_at_s",
          "rms_position_10_30_m", "rms_position_40_60_m"]


def _row(controller, gain, motors, thrust, outcome, at="", rms40=""):
    # as offboard/sweep writes results.csv: one row per run, the axes' values as plain text
    return {"controller": controller, "simbridge.personality": "px4", "scenario.output": "attitude",
            "scenario.mission": "figure8", "simbridge.rate_gain_scale": gain, "plant.motor_time_constant_s": motors,
            "plant.thrust_max_N": thrust, "outcome": outcome, "handed_over_at_s": at, "rms_position_10_30_m": "0.04",
            "rms_position_40_60_m": rms40}


def test_the_counts_the_median_and_the_letters(tmp_path):
    folder = tmp_path / "sweep-stock-grid-full-x500"
    folder.mkdir()
    rows = [_row("ssnn-appc", "1.0", "0.02", "34.19", "tracked", rms40="0.05"),
            _row("ssnn-appc", "1.0", "0.05", "34.19", "tracked", rms40="0.07"),
            _row("ssnn-appc", "0.3", "0.02", "27.352", "handed_over", at="8.825"),
            _row("ssnn-appc", "2.0", "0.08", "41.028", "lost"),
            _row("px4-pos", "1.0", "0.02", "34.19", "handed_over", at="32.7"),
            _row("px4-pos", "0.3", "0.02", "27.352", "degraded", rms40="0.9")]
    with open(folder / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(rows)

    # T / D / H / L, then the median RMS 40-60 s of the tracked runs only (figure8)
    assert grid_maps.summary(folder) == ["| x500 | px4 | attitude | figure8 | 2 / 0 / 1 / 1, 0.060 | 0 / 1 / 1 / 0 |"]
    lines = grid_maps.maps(folder)
    assert lines[0] == "**x500, px4, attitude, figure8** (ssnn-appc)"
    by_row = {tuple(c.strip() for c in line.split("|")[1:3]): [c.strip() for c in line.split("|")[3:6]]
              for line in lines if line.startswith("| x")}
    assert by_row[("x0.3", "20 ms")] == ["H 8.8", "-", "-"]  # -20 % thrust is the first column
    assert by_row[("x1", "20 ms")] == ["-", "T", "-"]
    assert by_row[("x1", "50 ms")] == ["-", "T", "-"]
    assert by_row[("x2", "80 ms")] == ["-", "-", "L"]
    assert len(by_row) == 9
