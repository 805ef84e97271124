"""bench/grid_crossover.py: each run's stock rate-loop crossover from its own vehicle, and the counts by band."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import grid_crossover  # noqa: E402

from offboard.config import load_config  # noqa: E402
from offboard.model.plant import PlantParams  # noqa: E402
from offboard.model.stock_loops import mixer_authority  # noqa: E402

FIELDS = ["controller", "simbridge.personality", "scenario.mission", "simbridge.rate_gain_scale",
          "plant.motor_time_constant_s", "plant.thrust_max_N", "outcome"]


def test_the_crossover_is_the_stock_p_times_the_authority_over_the_inertia():
    x500 = ROOT / "configs" / "airframes" / "x500_autopilot.toml"
    p = PlantParams.from_model(load_config(x500).plant)
    for pers, name in (("px4", "MC_ROLLRATE_P"), ("ardupilot", "ATC_RAT_RLL_P")):
        a = grid_crossover.roll_alpha(x500, pers, float(p.thrust_max_N))
        assert a == pytest.approx(mixer_authority(p, pers)[0] / p.inertia_kg_m2[0])
    # the measured figures of inner-loop.md section 8: PX4's loop on the x500 about 26 rad/s, ArduCopter's 17
    assert grid_crossover.stock_roll_p("px4") * grid_crossover.roll_alpha(x500, "px4", 34.19) == pytest.approx(26.5, abs=0.5)
    assert grid_crossover.stock_roll_p("ardupilot") * grid_crossover.roll_alpha(x500, "ardupilot", 34.19) == \
        pytest.approx(16.8, abs=0.5)
    # more thrust on the same rotors: proportionally more authority
    assert grid_crossover.roll_alpha(x500, "px4", 41.028) == pytest.approx(1.2 * grid_crossover.roll_alpha(x500, "px4", 34.19))


def test_runs_are_counted_in_the_band_of_their_own_vehicle(tmp_path):
    folder = tmp_path / "sweep-stock-grid-full-x500"
    folder.mkdir()
    (folder / "spec.toml").write_text('[sweep]\nconfig = "../airframes/x500_autopilot.toml"\n')  # as the sweep keeps it
    rows = [("ssnn-appc", "px4", "figure8", "1.0", "0.02", "34.19", "tracked"),      # ~26 rad/s
            ("ssnn-appc", "px4", "figure8", "0.3", "0.02", "34.19", "handed_over"),  # ~8 rad/s
            ("ssnn-appc", "ardupilot", "square", "2.0", "0.08", "34.19", "tracked"),  # ~34 rad/s
            ("px4-pos", "px4", "figure8", "1.0", "0.02", "34.19", "degraded")]       # not ssnn-appc: not counted
    with open(folder / "results.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(FIELDS)
        w.writerows(rows)
    runs = grid_crossover.runs([folder])
    assert len(runs) == 3
    fig8 = grid_crossover.table(runs, "figure8")
    assert "| 6-9 | 0 / 1 | 0 / 1 | - | - |" in fig8 and "| 25-30 | 1 / 1 | 1 / 1 | - | - |" in fig8
    assert "| 30-40 | 1 / 1 | - | - | 1 / 1 |" in grid_crossover.table(runs, "square")
    png = tmp_path / "c.png"
    grid_crossover.figure(runs, png)
    assert png.stat().st_size > 10_000
