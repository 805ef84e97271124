"""bench/thrust_budget.py, the exemption of issue 21's thrust-limited cells (docs/results/stress-simplex.md section
9): the thrust the path needs, and what an idealised vehicle on that thrust misses. Pure arithmetic, offline."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import thrust_budget  # noqa: E402


def test_the_paper_frame_has_the_thrust_and_the_heavy_cell_has_not():
    t = np.arange(0.0, 60.0, 0.01)
    paper = thrust_budget.needed_thrust_N(t, 2.0)
    heavy = thrust_budget.needed_thrust_N(t, 2.5)
    assert paper.max() < 30.0 and heavy[t < 30.0].max() < 30.0 < heavy[t >= 30.0].max()
    assert np.allclose(heavy, 1.25 * paper), "the needed thrust is linear in the mass"


def test_an_idealised_vehicle_tracks_the_paper_frame_and_misses_the_heavy_one_by_metres():
    """The point mass with the thrust vector as asked: on the paper frame's 30 N it stays on the path (so what it
    misses is the thrust's, not the law's); at 2.5 kg it runs metres off after the jump and comes back by 60 s."""
    paper = thrust_budget.point_mass_errors(2.0, 30.0, 4.0, 4.0, dt=0.002)
    assert paper.max() < 0.01, paper.max()
    heavy = thrust_budget.point_mass_errors(2.5, 30.0, 4.0, 4.0, dt=0.002)
    t = np.arange(len(heavy)) * 0.002
    assert heavy[t < 30.0].max() < 0.01 and heavy[t >= 30.0].max() > 5.0 and heavy[-1] < 1.0, \
        (heavy[t >= 30.0].max(), heavy[-1])
