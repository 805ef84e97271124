"""How much of each velocity innovation the Kalman front end passes on, by the gap between estimates (not a test).

    python bench/kalman_gain.py

[estimator] kind = "kalman" (offboard/control/estimator.py): per axis [p, v, d], white-noise jerk of intensity q,
measured p and v (r_p = 2 mm, r_v = 1 cm/s: x500.toml's [estimator]). Stepped at a fixed gap h until its gain has
settled; printed: the steady-state gain of a velocity innovation into the velocity estimate, K_vv, and the velocity
estimate's noise (the standard deviation the white velocity and position noise leave in it, from the settled
covariance). The prior velocity variance grows as q h^3 / 3, so the gain grows with the gap: a 50 Hz stream with
30 % jitter gives gaps up to 26 ms.
"""

from __future__ import annotations

import numpy as np

from offboard.control.estimator import EstimatorParams, PositionKalman


def settled(q: float, h: float, rp: float = 0.002, rv: float = 0.01, n: int = 4000) -> tuple[float, float]:
    """(K_vv, the velocity estimate's standard deviation m/s) of the filter stepped at gap h with zero input."""
    kf = PositionKalman(EstimatorParams(rp, rv, q))
    z = np.zeros(3)
    for k in range(n):
        kf.step(k * h, z, z, z)
    P = kf.P[0]
    # one more predict, the gain of the update that follows (module docstring's F, Q)
    F = np.array([[1.0, h, 0.5 * h * h], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    Q = q * np.array([[h**5 / 20, h**4 / 8, h**3 / 6], [h**4 / 8, h**3 / 3, h**2 / 2], [h**3 / 6, h**2 / 2, h]])
    Pp = F @ P @ F.T + Q
    H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    K = Pp @ H.T @ np.linalg.inv(H @ Pp @ H.T + np.diag([rp * rp, rv * rv]))
    return float(K[1, 1]), float(np.sqrt(P[1, 1]))


def main() -> int:
    qs = (100.0, 10.0, 3.0)
    print("| gap h (ms) | stream | " + " | ".join(f"q = {q:g}: K_vv, v noise (mm/s)" for q in qs) + " |")
    print("|---|---|" + "---|" * len(qs))
    for h_ms, what in ((4.0, "250 Hz"), (10.0, "100 Hz"), (13.0, "100 Hz +30 %"), (20.0, "50 Hz"),
                       (26.0, "50 Hz +30 %")):
        cells = []
        for q in qs:
            k, sd = settled(q, h_ms / 1000.0)
            cells.append(f"{k:.2f}, {1000 * sd:.1f}")
        print(f"| {h_ms:g} | {what} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
