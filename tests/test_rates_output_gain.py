"""The ``rates`` output through PX4's stock rate loop on SIH does not limit-cycle (sih_autopilot.toml [controller]).

There (41)'s z_a is the body-rate setpoint sent to the autopilot. With Table 1's ka1 = ka2 = 2.8 and sig^0.6's
unbounded slope near 0, SIH's ~12 rad/s stock rate loop made it a ~2 Hz limit cycle (docs/results/stock-loops.md
"The rates output on SIH"): offline, hover, 1 Hz high-passed roll 0.227 rad RMS; 0.007 rad with the file's gains.
Offline through the same stock loop simbridge runs (offboard/model/stock_loops.py), the file's realistic estimate.

The same cap on the x500 (x500_autopilot.toml [controller]): after the t = 30 s jump the attitude loop stays
within 0.2 rad with it, and with Table 1's gains too. Table 1's swung there only while the offline supervisor
re-opened envelopes on unsent torques (docs/results/stock-loops.md "The rates output on the x500 after the jump").
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.signal import butter, filtfilt

from offboard.config import load_config
from offboard.recorder import LOG_COLUMNS
from offboard.sim import run_simulation

SIH_AP = Path(__file__).resolve().parents[1] / "configs" / "airframes" / "sih_autopilot.toml"
X500_AP = SIH_AP.with_name("x500_autopilot.toml")
SETS = ["simbridge.personality=px4", "simbridge.inner_loop=stock", "scenario.output=rates", "scenario.mission=hover"]
TABLE_1 = ["controller.ka1=[2.8,2.8,2.8]", "controller.ka2=[2.8,2.8,2.8]", "controller.linear_zone=[0,0,0,0]"]
DURATION_S = 10.0  # OURS: past the climb (3 s) into the hover, where the limit cycle had grown (measured from ~4 s)
# OURS: between the two measured figures (0.007-0.010 rad with the file's gains, 0.22-0.24 with Table 1's)
SHAKE_BOUND_RAD = 0.05


def flown_log(path: Path, overrides: list[str], duration_s: float):
    """ssnn-appc offline with ``overrides``, finite to the end: a function of a log column's name (its values)."""
    run = run_simulation(load_config(path, overrides=overrides), "ssnn-appc", duration_s=duration_s, progress=False)
    assert run.completed and not run.nonfinite
    cols = list(LOG_COLUMNS)
    return lambda name: run.log[:, cols.index(name)]


def shake_rad(overrides: list[str]) -> float:
    """RMS of roll and pitch above 1 Hz from 5 s on (rad): the manoeuvre-free part of the attitude."""
    col = flown_log(SIH_AP, SETS + overrides, DURATION_S)
    t = col("t_s")
    grid = np.arange(5.0, t[-1], 0.01)
    b, a = butter(2, 1.0 / 50.0, "high")
    return max(float(np.std(filtfilt(b, a, np.interp(grid, t, col(k))))) for k in ("euler_phi", "euler_theta"))


@pytest.mark.parametrize("overrides, shakes", [([], False), (TABLE_1, True)], ids=["file", "table-1"])
def test_the_rates_output_through_sihs_stock_rate_loop_holds_still(overrides, shakes):
    """With the file's gains the hover holds still; with Table 1's (the same file otherwise) it shakes: the test
    tells the two apart."""
    assert (shake_rad(overrides) > SHAKE_BOUND_RAD) == shakes


# OURS: figure8 to 38 s, noise off, the window 33-38 s after the jump's first transient. Measured (controller.csv):
# the largest roll / pitch error of the attitude loop there 0.073 rad with the file's gains, 0.090 rad with Table
# 1's. Table 1's once swung (0.354 rad, tilt past 45 deg from 40 s, handed over at 41.8 s), but only offline, where
# the supervisor re-opened the attitude envelopes on the controller's own torques, which the rates output never
# sends; the service never did that (offboard/supervisor.py channels_sent)
X500_DURATION_S, X500_WINDOW_S, X500_ATT_ERROR_BOUND_RAD = 38.0, (33.0, 38.0), 0.2


@pytest.mark.parametrize("overrides", [[], TABLE_1], ids=["file", "table-1"])
def test_the_x500s_rates_output_after_the_jump_does_not_swing(overrides):
    """x500_autopilot.toml, rates, figure8 through PX4's stock loop, noise off, the supervisor on as the file
    ships: the attitude loop stays within 0.2 rad after the jump with the file's gains and with Table 1's. With
    Table 1's it fails if the supervisor counts the unsent torques' saturation again."""
    sets = ["noise.profile=none", "scenario.mission=figure8", "simbridge.personality=px4",
            "simbridge.inner_loop=stock", "scenario.output=rates"]
    col = flown_log(X500_AP, sets + overrides, X500_DURATION_S)
    t = col("t_s")
    w = (t >= X500_WINDOW_S[0]) & (t < X500_WINDOW_S[1])
    worst = float(max(np.abs(col("e_att_phi")[w]).max(), np.abs(col("e_att_theta")[w]).max()))
    assert worst < X500_ATT_ERROR_BOUND_RAD, worst
