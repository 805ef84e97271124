"""Why px4-pos alone is lost at ~33 s on every cell (not a test): its gains, not a missing part.

px4-pos (offboard/control/px4_pos.py) has what PX4's mc_pos_control has: the velocity integral (MPC_*_VEL_I_ACC),
the vertical and horizontal anti-windup, the thrust limits with MPC_THR_XY_MARG, the tilt limit. What loses the
paper's flight is how much of (65) a PID velocity loop with PX4's stock gains lets through. This script flies the
cascade's *linear* error dynamics, per axis, with perfect inner loops, no limits and the reference's feed-forward:

    e = p - p_ref,  vel_sp - v_ref = -K_p e,  (1 + K_d) e'' = -K_v (K_p e + e') + I + d(t),  I' = -K_i (K_p e + e')

with d(t) the translational part of (65) (``offboard.model.scenario.disturbance``), from e = 0 at 10 s. If the
linear loop, which nothing saturates, is lost (|e| >= 2 m) when the nonlinear px4-pos is, the loss is the
disturbance rejection the gains give (|e/d| = |s / (s^3 + K_v s^2 + (K_v K_p + K_i) s + K_i K_p)| per axis,
0.57 s^2 at the 0.8 rad/s of (65) after the jump for PX4's xy gains) and no missing feature.

Usage: python bench/px4_pos_disturbance.py    (a few seconds; prints a Markdown table)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from offboard.control.px4_pos import PX4PosParams  # noqa: E402
from offboard.model.scenario import disturbance  # noqa: E402

STOCK = PX4PosParams()
# (name, xy (K_p, K_v, K_i, K_d), z (K_p, K_v, K_i, K_d)): PX4's stock MPC_* gains, then stiffer ones (ours)
GAINS = [
    ("PX4 stock (MPC_XY_P 0.95, _VEL_P_ACC 1.8, _I_ACC 0.4; Z 1 / 4 / 2)",
     (STOCK.xy_p, STOCK.xy_vel_p, STOCK.xy_vel_i, STOCK.xy_vel_d), (STOCK.z_p, STOCK.z_vel_p, STOCK.z_vel_i, 0.0)),
    ("stock, MPC_XY_VEL_I_ACC 2", (STOCK.xy_p, STOCK.xy_vel_p, 2.0, STOCK.xy_vel_d),
     (STOCK.z_p, STOCK.z_vel_p, STOCK.z_vel_i, 0.0)),
    ("the safety gains (configs [simplex] safety_*: 2 / 4 / 4; Z 2 / 4 / 4)", (2.0, 4.0, 4.0, STOCK.xy_vel_d),
     (2.0, 4.0, 4.0, 0.0)),
]


def fly(xy, z, t0_s: float = 10.0, t1_s: float = 60.0, scale: float = 1.0):
    """The linear error norm |e|(t) (m) on a 10 ms grid, from e = 0 at t0_s."""
    gains = (xy, xy, z)

    def f(t, y):
        d = disturbance(t)[:3] * scale
        dy = np.empty(9)
        for i, (kp, kv, ki, kd) in enumerate(gains):
            e, ed, integral = y[3 * i:3 * i + 3]
            dy[3 * i], dy[3 * i + 1] = ed, (-kv * (kp * e + ed) + integral + d[i]) / (1.0 + kd)
            dy[3 * i + 2] = -ki * (kp * e + ed)
        return dy

    t = np.arange(t0_s, t1_s, 0.01)
    sol = solve_ivp(f, (t0_s, t1_s), np.zeros(9), t_eval=t, max_step=0.005)
    return t, np.linalg.norm(sol.y[0::3], axis=0)


def main() -> int:
    print("| gains | lost at (linear, 2 m) | max error 10-30 s | max error 30-60 s |")
    print("|---|---|---|---|")
    for name, xy, z in GAINS:
        t, n = fly(xy, z)
        lost = f"{t[np.argmax(n >= 2.0)]:.1f} s" if np.any(n >= 2.0) else "never"
        print(f"| {name} | {lost} | {n[t < 30].max():.2f} m | {n[t >= 30].max():.2f} m |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
