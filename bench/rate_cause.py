"""Why a 50 Hz estimate lost SSNN-APPC, and what the predictor does: docs/results/estimate.md "The state rate" (its figure and table).

x500.toml, figure8, torque output offline, a 50 Hz stream, seed 0, the supervisor on as the file ships; one change
at a time:

  1. the noiseless truth at 50 Hz, the output held 20 ms between estimates;
  2. the same truth 5 ms old (the realistic profile's delay_s), still held;
  3. 2 with the predictor: the cascade at its own fast step, the estimate moved forward by its age and between
     estimates by the model with the held outputs ([estimator] fast_step_hz, delay_s);
  4. the realistic estimate (noise, drift, 5 ms, 10 % jitter), held (the file as it ships);
  5. 4 with the predictor and the Kalman filter's velocity gain cut (configs/sweeps/realistic-rates-fast.toml's set);
  6. 1 with only the 1 cm/s white velocity noise and the predictor, the file's Kalman filter (q = 100);
  7. 6 with q = 10 and the 50 ms blend of 5.

    python bench/rate_cause.py            # writes docs/figures/rate_cause.png, prints the Markdown table
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.config import load_config  # noqa: E402
from offboard.runlog import summarize  # noqa: E402
from offboard.sim import run_simulation  # noqa: E402

X500 = ROOT / "configs" / "airframes" / "x500.toml"
TRUTH = ["noise.profile=none", "noise.state_rate_hz=50"]
PREDICT = ["estimator.fast_step_hz=500", "estimator.delay_s=0.005"]
FAST = PREDICT + ["estimator.jerk_intensity=10", "estimator.blend_s=[0.05, 0.0]"]
VEL = TRUTH + ["noise.velocity_m_s=0.01"]
RUNS = [
    ("1 truth, 50 Hz, held", TRUTH),
    ("2 truth 5 ms old, held", TRUTH + ["noise.delay_s=0.005"]),
    ("3 = 2 + predictor", TRUTH + ["noise.delay_s=0.005"] + PREDICT),
    ("4 realistic, held (as shipped)", ["noise.state_rate_hz=50"]),
    ("5 = 4 + predictor, q 10, blend", ["noise.state_rate_hz=50"] + FAST),
    ("6 velocity noise only + predictor", VEL + PREDICT),
    ("7 = 6 + q 10, blend", VEL + FAST),
]


def main() -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    print("| run | outcome | RMS 10-30 / 40-60 (m) | torque steps saturated |")
    print("|---|---|---|---|")
    for label, sets in RUNS:
        cfg = load_config(X500, sets)
        r = run_simulation(cfg, "ssnn-appc", progress=False, duration_s=None)
        s = summarize(r)
        t = np.asarray(r.time_s)
        err = np.linalg.norm(np.asarray(r.position_error_m), axis=1)
        sat = np.any(np.asarray(r.saturated)[:, 1:3], axis=1).astype(float)
        w = max(1, int(round(0.5 / max(np.median(np.diff(t)), 1e-3))))  # a 0.5 s moving mean
        ax1.plot(t, err, lw=0.8, label=label)
        ax2.plot(t[w - 1:], np.convolve(sat, np.ones(w) / w, mode="valid"), lw=0.8, label=label)
        rms = s["rms_position_m"]
        outcome = s["outcome"] + (f" at {s['handed_over_at_s']:.1f} s" if s.get("handed_over_at_s") else "")
        f = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
        print(f"| {label} | {outcome} | {f(rms.get('10-30'))} / {f(rms.get('40-60'))} | "
              f"{100 * s['saturation_fraction']:.1f}% |", flush=True)
    ax1.set_ylabel("true position error |e_p| (m)")
    ax1.set_ylim(0, 0.4)
    ax1.axvline(30.0, color="k", lw=0.5, ls=":")
    ax1.legend(fontsize=7, ncol=2)
    ax1.set_title("x500, figure8, 50 Hz estimate, torque output: what loses it and what the predictor does")
    ax2.set_ylabel("roll/pitch torque saturated (0.5 s mean)")
    ax2.set_xlabel("t (s)")
    ax2.axvline(30.0, color="k", lw=0.5, ls=":")
    out = ROOT / "docs" / "figures" / "rate_cause.png"
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"\nwrote {out.relative_to(ROOT)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
