"""What limits figure8 after the t = 30 s jump through PX4's stock loop, and what the disturbance observer changes
(docs/results/stock-loops.md "After the jump"): x500_autopilot.toml, PX4 personality, stock loop, `attitude`
output, figure8, offline, noise off, flown with the observer off ([controller] observer_bandwidth_rad_s = 0, the
file before) and as the file ships; from each flight's controller.csv, per window: the RMS and max position error,
how much of the time PX4's setpoint limits bite (the thrust vector's demand before them against what is sent), the
demanded tilt against MPC_TILTMAX_AIR 45 deg, the thrust demand against the 34.19 N maximum, and the SSNN's hat D
against the true d_v (least-squares gain). Writes docs/figures/stock_jump.png and prints the table.

    python bench/stock_jump.py                 # flies both (two `python -m offboard simulate` runs)
    python bench/stock_jump.py --runs DIR      # keep the run folders in DIR (and re-use them if there)
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "airframes" / "x500_autopilot.toml"
SETS = ["simbridge.personality=px4", "simbridge.inner_loop=stock", "scenario.output=attitude", "noise.profile=none"]
CASES = {"observer off (before)": ["controller.observer_bandwidth_rad_s=0"], "observer on (the file)": []}
WINDOWS = [(10.0, 30.0), (30.0, 32.0), (32.0, 40.0), (40.0, 54.0)]
TILT_MAX_DEG, THRUST_MAX_N = 45.0, 34.19


def fly(out: Path, extra: list[str]) -> None:
    if (out / "controller.csv").exists():
        return
    sets = [a for s in SETS + extra for a in ("--set", s)]
    subprocess.run([sys.executable, "-m", "offboard", "simulate", "--config", str(CONFIG), "--mission", "figure8",
                    *sets, "--out", str(out), "--quiet"], check=True, cwd=ROOT)


def load(run: Path) -> dict:
    raw = np.genfromtxt(run / "controller.csv", delimiter=",", names=True)
    return {n: raw[n] for n in raw.dtype.names}


def rows(d: dict) -> list[str]:
    t = d["t_s"]
    e = np.sqrt(d["e_pos_x"] ** 2 + d["e_pos_y"] ** 2 + d["e_pos_z"] ** 2)
    tilt_d = np.degrees(np.arccos(np.cos(d["euler_d_phi"]) * np.cos(d["euler_d_theta"])))
    limited = np.abs(d["thrust_demand_N"] - d["thrust_N"]) > 1e-6
    out = []
    for a, b in WINDOWS:
        w = (t >= a) & (t < b)
        gains = []
        for ax in "xyz":
            x, y = d[f"d_true_{ax}"][w], d[f"d_hat_{ax}"][w]
            gains.append(float(x @ y / (x @ x)))
        out.append(f"{a:.0f}-{b:.0f} s | {np.sqrt(np.mean(e[w] ** 2)):.3f} | {e[w].max():.3f} | "
                   f"{100 * limited[w].mean():.1f} % | {tilt_d[w].max():.1f} | {100 * (tilt_d[w] > TILT_MAX_DEG - 0.1).mean():.1f} % | "
                   f"{d['thrust_demand_N'][w].max():.1f} | {' / '.join(f'{g:.2f}' for g in gains)}")
    return out


def plot(runs: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    for (name, d), col in zip(runs.items(), ("tab:red", "tab:blue")):
        t = d["t_s"]
        ax[0].plot(t, np.sqrt(d["e_pos_x"] ** 2 + d["e_pos_y"] ** 2 + d["e_pos_z"] ** 2), color=col, lw=0.9, label=name)
        ax[1].plot(t, d["thrust_demand_N"], color=col, lw=0.8, label=f"{name}: demand before the limits")
        ax[2].plot(t, np.degrees(np.arccos(np.cos(d["euler_d_phi"]) * np.cos(d["euler_d_theta"]))), color=col, lw=0.8,
                   label=name)
        ax[3].plot(t, d["d_hat_y"], color=col, lw=0.8, label=f"SSNN hat D_y, {name}")
    d0 = next(iter(runs.values()))
    ax[0].plot(d0["t_s"], d0["rho_x"], "k--", lw=0.8, label="rho_x (1.0 m floor)")
    ax[1].axhline(THRUST_MAX_N, color="k", ls="--", lw=0.8, label="thrust_max 34.19 N")
    ax[2].axhline(TILT_MAX_DEG, color="k", ls="--", lw=0.8, label="MPC_TILTMAX_AIR 45 deg")
    ax[3].plot(d0["t_s"], d0["d_true_y"], "k", lw=0.8, label="true d_y of (65)")
    for a, lab in zip(ax, ("|e_p| (m)", "thrust (N)", "demanded tilt (deg)", "d_y (m/s^2)")):
        a.set_ylabel(lab)
        a.axvline(30.0, color="grey", lw=0.5)
        a.legend(fontsize=7, loc="upper left")
    ax[0].set_ylim(0, 1.2)
    ax[-1].set_xlabel("t (s)")
    fig.suptitle("x500_autopilot.toml through PX4's stock loop, attitude output, figure8, offline, noise off", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=Path, default=None)
    args = ap.parse_args()
    base = args.runs or Path(tempfile.mkdtemp(prefix="stock-jump-"))
    runs = {}
    for k, (name, extra) in enumerate(CASES.items()):
        fly(base / f"case{k}", extra)
        runs[name] = load(base / f"case{k}")
    print("| flight | window | RMS (m) | max (m) | limits bite | demanded tilt max (deg) | at 45 deg | "
          "thrust demand max (N) | SSNN hat D / d_v gain x / y / z |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, d in runs.items():
        for r in rows(d):
            print(f"| {name} | {r} |")
    out = ROOT / "docs" / "figures" / "stock_jump.png"
    plot(runs, out)
    print(f"written: {out}")


if __name__ == "__main__":
    main()
