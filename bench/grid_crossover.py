"""docs/results/inner-loop.md section 8: issue 20's grid against one number, the stock rate loop's crossover.

    python bench/grid_crossover.py runs/sweep-stock-grid-full-x500 runs/sweep-stock-grid-full-sih ... [--figure PNG]

The stock rate loops (PX4's mc_rate_control, ArduCopter's AC_AttitudeControl rate PIDs) act on the rate error in
rad/s and output a normalised torque, which the mixer turns into N m: ``offboard.model.stock_loops.mixer_authority``
(the rotors' thrust, lever and the personality's mixer normalisation). So the roll rate loop's crossover is about

    omega_c = P x rate_gain_scale x authority / J_xx        (rad/s; P: MC_ROLLRATE_P 0.15, ATC_RAT_RLL_P 0.135)

and the same stock gains give a vehicle with more thrust per inertia a faster loop. For each sweep folder
(results.csv and the spec.toml copy the sweep keeps) every ssnn-appc run's omega_c is computed from its own vehicle
(the file's [plant] with the run's thrust), and the runs are counted by band of omega_c: tracked of all, by motor
lag, figure8 and the square apart. ``--figure`` draws the same as the tracked fraction against omega_c.
"""

from __future__ import annotations

import argparse
import csv
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BANDS = (0, 6, 9, 12, 15, 18, 21, 25, 30, 40, 60, 1000)  # rad/s
LAGS = (0.02, 0.05, 0.08)  # s, the grid's motor lags


def _config_of(folder: Path) -> Path:
    """The airframe file the sweep flew: its spec's [sweep] config, relative to the spec as written (configs/sweeps)."""
    rel = tomllib.loads((folder / "spec.toml").read_text())["sweep"]["config"]
    for base in (folder, ROOT / "configs" / "sweeps"):
        if (base / rel).is_file():
            return (base / rel).resolve()
    raise FileNotFoundError(f"{folder}: the spec's config {rel!r} is not found")


def stock_roll_p(personality: str) -> float:
    from offboard.model.stock_loops import stock_defaults
    return stock_defaults(personality)("MC_ROLLRATE_P" if personality == "px4" else "ATC_RAT_RLL_P")


def roll_alpha(config: Path, personality: str, thrust_max_N: float) -> float:
    """rad/s^2 per unit of the stock loop's normalised roll torque, on the vehicle ``config``'s [plant] at that thrust."""
    from offboard.config import load_config
    from offboard.model.plant import PlantParams
    from offboard.model.stock_loops import mixer_authority
    p = PlantParams.from_model(load_config(config, [f"plant.thrust_max_N={thrust_max_N!r}"]).plant)
    return float(mixer_authority(p, personality)[0] / p.inertia_kg_m2[0])


def runs(folders: list[Path], controller: str = "ssnn-appc") -> list[dict]:
    """Every run of ``controller``: its crossover ``omega``, mission, motor lag and outcome."""
    out, alpha = [], {}
    for folder in folders:
        config = _config_of(folder)
        for r in csv.DictReader(open(folder / "results.csv")):
            if r["controller"].strip('"') != controller:
                continue
            pers, thrust = r["simbridge.personality"].strip('"'), float(r["plant.thrust_max_N"])
            if (config, pers, thrust) not in alpha:
                alpha[config, pers, thrust] = roll_alpha(config, pers, thrust)
            omega = stock_roll_p(pers) * float(r["simbridge.rate_gain_scale"]) * alpha[config, pers, thrust]
            out.append({"omega": omega, "mission": r["scenario.mission"].strip('"'), "outcome": r["outcome"],
                        "lag": float(r["plant.motor_time_constant_s"])})
    return out


def table(rows: list[dict], mission: str) -> list[str]:
    """The band table of ``mission``: tracked / all, then by motor lag."""
    out = [f"| omega_c (rad/s) | {mission}: tracked / all | 20 ms | 50 ms | 80 ms |", "|---|---|---|---|---|"]
    for lo, hi in zip(BANDS[:-1], BANDS[1:]):
        band = [r for r in rows if r["mission"] == mission and lo <= r["omega"] < hi]
        if not band:
            continue
        cells = [f"{sum(r['outcome'] == 'tracked' for r in band)} / {len(band)}"]
        for lag in LAGS:
            b = [r for r in band if abs(r["lag"] - lag) < 1e-9]
            cells.append(f"{sum(r['outcome'] == 'tracked' for r in b)} / {len(b)}" if b else "-")
        out.append(f"| {lo}-{hi if hi < 1000 else ''} | " + " | ".join(cells) + " |")
    return out


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, mission in zip(axes, ("figure8", "square")):
        for lag, style in zip(LAGS, ("o-", "s--", "^:")):
            xs, ys = [], []
            for lo, hi in zip(BANDS[:-1], BANDS[1:]):
                b = [r for r in rows if r["mission"] == mission and abs(r["lag"] - lag) < 1e-9 and lo <= r["omega"] < hi]
                if b:
                    xs.append(sum(r["omega"] for r in b) / len(b))
                    ys.append(sum(r["outcome"] == "tracked" for r in b) / len(b))
            ax.plot(xs, ys, style, label=f"motors {lag * 1000:.0f} ms")
        ax.set_xscale("log")
        ax.set_title(mission)
        ax.set_xlabel("omega_c = P x gain scale x authority / J_xx (rad/s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("fraction of runs tracked")
    fig.suptitle("issue 20's grid: ssnn-appc tracked, by the stock rate loop's crossover (bench/grid_crossover.py)")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("folders", nargs="+", type=Path, help="sweep output folders (results.csv and spec.toml)")
    ap.add_argument("--figure", type=Path, help="also draw the tracked fraction against omega_c to this PNG")
    a = ap.parse_args()
    rows = runs(a.folders)
    for mission in ("figure8", "square"):
        print("\n".join(table(rows, mission)) + "\n")
    if a.figure:
        figure(rows, a.figure)
        print(f"wrote {a.figure}")


if __name__ == "__main__":
    main()
