"""The thrust budget of a stress cell (not a test): what perfect tracking of the paper's mission needs.

Along (64) under (65), a vehicle of mass m that tracks exactly needs the thrust m |a_d(t) - d_v(t) + g e_z| (from
(1): m (dv/dt) = f R e_z - m g e_z + m d_v, with dv/dt = a_d). Where that exceeds the thrust there is, no controller
can stay on the path: this is how the mass +25 % cell (2.5 kg on the paper's 30 N) is exempt from the 2 m.

Usage: python bench/thrust_budget.py [--mass-kg 2.5] [--thrust-max-n 30] [--scale 1] [--point-mass]
       (prints Markdown tables; --point-mass adds what an idealised vehicle on that thrust misses)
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


def point_mass_errors(mass_kg: float, thrust_max_N: float, kp: float, kd: float, g: float = 9.8,
                      scale: float = 1.0, dt: float = 0.001, duration_s: float = 60.0) -> np.ndarray:
    """The position error norm (m) of an idealised vehicle along (64) under (65) x ``scale``: a point mass whose
    thrust vector is exactly the one asked (no attitude loop, no lag, no estimate), asked by a PD with the path's
    feed-forward, m (a_d + kp e + kd de/dt - d_v + g e_z), and scaled whole into ``thrust_max_N`` when it asks for
    more (so that neither the climb nor the path is starved). Explicit Euler at ``dt``; starts on the path. What it
    misses bounds, roughly, what any controller on that thrust misses: not a proof (one law, gains tried by hand)."""
    buf = Reference()
    reference(0.0, 0.0, buf)
    p, v = buf.position_m.copy(), buf.velocity_m_s.copy()
    up = np.array([0.0, 0.0, g])
    n = int(round(duration_s / dt))
    out = np.empty(n)
    for k in range(n):
        t = k * dt
        reference(t, 0.0, buf)
        d = scale * disturbance(t)[:3]
        e = buf.position_m - p
        f = mass_kg * (buf.acceleration_m_s2 + kp * e + kd * (buf.velocity_m_s - v) - d + up)
        f[2] = max(f[2], 0.1 * mass_kg * g)
        norm = float(np.linalg.norm(f))
        if norm > thrust_max_N:
            f *= thrust_max_N / norm
        v = v + dt * (f / mass_kg - up + d)
        p = p + dt * v
        out[k] = float(np.linalg.norm(e))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mass-kg", type=float, default=2.5)
    ap.add_argument("--thrust-max-n", type=float, default=30.0)
    ap.add_argument("--scale", type=float, default=1.0, help="(65) times this")
    ap.add_argument("--g", type=float, default=9.8, help="m/s^2 (the paper frame's [model] gravity_m_s2)")
    ap.add_argument("--point-mass", action="store_true",
                    help="also fly the idealised point mass (point_mass_errors) over a small grid of PD gains and "
                         "print its largest error after the jump for each (about 1 s a gain pair)")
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
    if a.point_mass:
        print("\nThe idealised point mass (its thrust vector exactly as asked, scaled into the thrust there is):\n")
        print("| PD gains kp (1/s^2), kd (1/s) | largest error 30-60 s | error at 60 s |")
        print("|---|---|---|")
        for kp, kd in ((0.5, 1.0), (1.0, 2.0), (2.0, 3.0), (4.0, 4.0), (9.0, 6.0), (25.0, 10.0)):
            e = point_mass_errors(a.mass_kg, a.thrust_max_n, kp, kd, a.g, a.scale)
            print(f"| {kp:g}, {kd:g} | {e[t >= 30.0].max():.2f} m | {e[-1]:.2f} m |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
