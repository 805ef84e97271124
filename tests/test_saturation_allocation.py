"""[controller] saturation_allocation (OURS; docs/results/stress-simplex.md section 10): a thrust vector of (38)
beyond thrust_max is allocated PX4's way ("px4": the horizontal first up to saturation_xy_margin, then the vertical,
then the horizontal what is left) instead of clipped along its direction by (4) ("direction", the paper's). Beside
the law: the allocation's guarantees by property, its being inert below thrust_max, and the thrust dip it flies."""

from __future__ import annotations

import functools
import math
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from offboard.config import ConfigError, load_config
from offboard.control.cascade import SSNNAPPC, _limit_demand

from conftest import PAPER, ROOT

sys.path.insert(0, str(ROOT / "bench"))
import stress  # noqa: E402  (bench/stress.py: the matrix's stresses and its per-run check)


@functools.cache
def _params(margin=0.5):
    cfg = load_config(PAPER, ["controller.saturation_allocation=px4", f"controller.saturation_xy_margin={margin}"])
    return SSNNAPPC(cfg).params


@settings(max_examples=300, deadline=None)
@given(st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.floats(-1e6, 1e6), st.sampled_from([0.0, 0.3, 0.5]))
def test_the_allocation_is_finite_within_thrust_max_and_inert_below_it(ux, uy, uz, margin):
    par = _params(margin)
    u = np.array([ux, uy, uz])
    fz = max(uz + par.g, par.min_vertical)
    demand = par.mass * math.sqrt(ux * ux + uy * uy + fz * fz)
    raw = _limit_demand(u, par)
    if demand <= par.thrust_max * (1 - 1e-9):
        assert math.isnan(raw) and list(u) == [ux, uy, uz]  # (38)'s own vector, untouched
        return
    if demand < par.thrust_max * (1 + 1e-9):
        return  # (at the boundary either is right)
    assert raw == pytest.approx(demand, rel=1e-9)
    f = par.mass * np.array([u[0], u[1], u[2] + par.g])
    assert np.all(np.isfinite(f)) and f[2] >= 0.0
    assert np.linalg.norm(f) <= par.thrust_max * (1 + 1e-9)
    h, h_demand = math.hypot(f[0], f[1]), par.mass * math.hypot(ux, uy)
    # the horizontal keeps its direction, and at least the margin of it (or all of it, if that is less), to within
    # rounding: PX4's sqrt(1 - a^2) is 1.0 for a below ~1.5e-8, so a horizontal that small can vanish
    assert h >= min(h_demand, margin * par.thrust_max) * (1 - 1e-6) - 1e-6 * par.thrust_max
    if h > 1e-6 * par.thrust_max:
        assert (f[0] * ux + f[1] * uy) >= h * math.hypot(ux, uy) * (1 - 1e-6)


def test_a_huge_vertical_demand_keeps_the_margin_of_horizontal_thrust():
    """PX4's MPC_THR_XY_MARG: with 100 times the thrust asked upwards and a 0.4 thrust_max sideways, the vertical gets
    sqrt(1 - 0.3^2) of thrust_max and the horizontal 0.3 (the margin); clipped along its direction (4) the horizontal
    would be 0.4 / 100 of it."""
    par = _params(0.3)
    t = par.thrust_max
    u = np.array([0.4 * t / par.mass, 0.0, 100 * t / par.mass - par.g])
    _limit_demand(u, par)
    f = par.mass * np.array([u[0], u[1], u[2] + par.g]) / t
    assert f == pytest.approx([0.3, 0.0, math.sqrt(1 - 0.09)], abs=1e-12)


def test_the_choice_and_margin_are_checked():
    with pytest.raises(ConfigError, match="saturation_allocation"):
        load_config(PAPER, ["controller.saturation_allocation=sideways"])
    with pytest.raises(ConfigError, match="saturation_xy_margin must be in"):
        load_config(PAPER, ["controller.saturation_xy_margin=0.7"])
