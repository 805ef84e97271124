"""docs/results/inner-loop.md section 7: issue 20's whole stock grid (configs/sweeps/stock-grid-full-*.toml), as tables.

    python bench/grid_maps.py runs/sweep-stock-grid-full-x500 runs/sweep-stock-grid-full-sih ... [--maps]

For every sweep folder's results.csv (one airframe file each) and every personality, output and mission: how many of
the 27 vehicles (rate-loop gains x thrust x motor lag) each controller ends tracked (T), degraded (D), handed over (H)
or lost (L), judged on the true flight offline, and the median RMS 40-60 s (figure8) or 10-30 s (the square) of its
tracked runs. ``--maps`` adds each combination's 9 x 3 map of letters: rows rate gains x motor lag, columns thrust
-20 % / 0 / +20 % (an H carries its hand-over time). The outcome of a run is its summary's; nothing is judged here.
"""

from __future__ import annotations

import argparse
import csv
import statistics
from collections import Counter
from pathlib import Path

LETTER = {"tracked": "T", "degraded": "D", "handed_over": "H", "lost": "L"}


def _v(row: dict, key: str) -> str:
    return row[key].strip('"')


def _window(mission: str) -> str:
    return "rms_position_40_60_m" if mission == "figure8" else "rms_position_10_30_m"


def _groups(rows: list[dict]) -> dict:
    out: dict = {}
    for r in rows:
        key = (_v(r, "simbridge.personality"), _v(r, "scenario.output"), _v(r, "scenario.mission"))
        out.setdefault(key, {}).setdefault(_v(r, "controller"), []).append(r)
    return out


def _counts(runs: list[dict], mission: str) -> str:
    c = Counter(LETTER.get(r["outcome"], "E") for r in runs)
    text = " / ".join(f"{c.get(k, 0)}" for k in "TDHL")
    rms = [float(r[_window(mission)]) for r in runs if r["outcome"] == "tracked" and r[_window(mission)]]
    return f"{text}" + (f", {statistics.median(rms):.3f}" if rms else "")


def summary(folder: Path) -> list[str]:
    rows = list(csv.DictReader(open(folder / "results.csv")))
    name = folder.name.replace("sweep-", "").replace("stock-grid-full-", "")
    out = []
    for (pers, output, mission), by_c in sorted(_groups(rows).items()):
        cells = [_counts(by_c.get(c, []), mission) for c in ("ssnn-appc", "px4-pos")]
        out.append(f"| {name} | {pers} | {output} | {mission} | {cells[0]} | {cells[1]} |")
    return out


def maps(folder: Path, controller: str = "ssnn-appc") -> list[str]:
    rows = [r for r in csv.DictReader(open(folder / "results.csv")) if _v(r, "controller") == controller]
    name = folder.name.replace("sweep-", "").replace("stock-grid-full-", "")
    thrusts = sorted({float(_v(r, "plant.thrust_max_N")) for r in rows})
    out = []
    for (pers, output, mission), by_c in sorted(_groups(rows).items()):
        runs = by_c[controller]
        out += [f"**{name}, {pers}, {output}, {mission}** ({controller})", "",
                "| rate gains | motors | " + " | ".join(("-20 %", "0", "+20 %")) + " |", "|---|---|---|---|---|"]
        for g in ("0.3", "1.0", "2.0"):
            for m in ("0.02", "0.05", "0.08"):
                line = []
                for t in thrusts:
                    r = [x for x in runs if _v(x, "simbridge.rate_gain_scale") == g
                         and _v(x, "plant.motor_time_constant_s") == m and float(_v(x, "plant.thrust_max_N")) == t]
                    if not r:
                        line.append("-")
                        continue
                    r = r[0]
                    letter = LETTER.get(r["outcome"], "E")
                    line.append(f"H {float(r['handed_over_at_s']):.1f}" if letter == "H" and r["handed_over_at_s"]
                                else letter)
                out.append(f"| x{float(g):g} | {int(float(m) * 1000)} ms | " + " | ".join(line) + " |")
        out.append("")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("folders", nargs="+", type=Path, help="sweep output folders (each with results.csv)")
    ap.add_argument("--maps", action="store_true", help="also print each combination's 9 x 3 map (ssnn-appc)")
    a = ap.parse_args()
    print("| file | personality | output | mission | ssnn-appc T / D / H / L, median RMS | px4-pos T / D / H / L, "
          "median RMS |")
    print("|---|---|---|---|---|---|")
    for f in a.folders:
        print("\n".join(summary(f)))
    if a.maps:
        print()
        for f in a.folders:
            print("\n".join(maps(f)))


if __name__ == "__main__":
    main()
