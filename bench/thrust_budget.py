"""The thrust budget of a stress cell (not a test): what perfect tracking of the paper's mission needs.

Along (64) under (65), a vehicle of mass m that tracks exactly needs the thrust m |a_d(t) - d_v(t) + g e_z| (from
(1): m (dv/dt) = f R e_z - m g e_z + m d_v, with dv/dt = a_d). Where that exceeds the thrust there is, no controller
can stay on the path: this is how the mass +25 % cell (2.5 kg on the paper's 30 N) is exempt from the 2 m.

Usage: python bench/thrust_budget.py [--mass-kg 2.5] [--thrust-max-n 30] [--scale 1]   (prints a Markdown table)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offboard.control.types import Reference  # noqa: E402
from offboard.model.scenario import disturbance, reference  # noqa: E402


def needed_thrust_N(t_s: np.ndarray, mass_kg: float, g: float = 9.8, scale: float = 1.0) -> np.ndarray:
    """m |a_d - d_v + g e_z| along (64) under (65) x ``scale`` at each time (N)."""
    buf, out = Reference(), np.empty(len(t_s))
    for k, t in enumerate(t_s):
        a = reference(float(t), 0.0, buf).acceleration_m_s2 - scale * disturbance(float(t))[:3]
        out[k] = mass_kg * float(np.linalg.norm(a + np.array([0.0, 0.0, g])))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mass-kg", type=float, default=2.5)
    ap.add_argument("--thrust-max-n", type=float, default=30.0)
    ap.add_argument("--scale", type=float, default=1.0, help="(65) times this")
    ap.add_argument("--g", type=float, default=9.8, help="m/s^2 (the paper frame's [model] gravity_m_s2)")
    a = ap.parse_args(argv)
    t = np.arange(0.0, 60.0, 0.001)
    f = needed_thrust_N(t, a.mass_kg, a.g, a.scale)
    print(f"mass {a.mass_kg} kg, thrust {a.thrust_max_n} N, (65) x {a.scale}: hover {a.mass_kg * a.g:.1f} N\n")
    print("| window | needed thrust, max | mean | time above the thrust there is |")
    print("|---|---|---|---|")
    for lo, hi in ((0.0, 30.0), (30.0, 60.0)):
        m = (t >= lo) & (t < hi)
        over = f[m] > a.thrust_max_n
        print(f"| {lo:.0f}-{hi:.0f} s | {f[m].max():.1f} N | {f[m].mean():.1f} N | {100 * over.mean():.1f} % "
              f"({over.sum() * 0.001:.1f} s) |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
