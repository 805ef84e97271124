"""docs/results/estimate.md "The state rate" (issue 19): the rate map of configs/sweeps/realistic-rates.toml (the cascade stepped per
estimate, px4-pos and ft-do beside it) and realistic-rates-fast.toml (the cascade at its own 250 Hz step, the
predictor between estimates), one row per state rate x jitter x controller.

    python bench/rates_table.py [--wide] runs/sweep-realistic-rates runs/sweep-realistic-rates-fast
    python bench/rates_table.py [--wide] runs/sweep-realistic-rates runs/sweep-realistic-rates-map  # 5 seeds

Judged on the true flight (offline); a run not tracked counts in "tracked" and not in the medians.
"""

from __future__ import annotations

import csv
import statistics
import sys
from pathlib import Path


def _f(v):
    return float(v) if v not in ("", None) else None


def _fmt(v, d=3):
    return "-" if v is None else f"{v:.{d}f}"


def rows_of(folder: Path, label: str) -> dict:
    out = {}
    for r in csv.DictReader(open(folder / "results.csv")):
        key = (float(r["noise.state_rate_hz"]), float(r["noise.jitter"]), f"{r['controller']}{label}")
        out.setdefault(key, []).append(r)
    return out


def wide(cells: dict) -> None:
    """One row per state rate x jitter, a column per controller: tracked, median RMS 10-30 / 40-60 (m)."""
    names = sorted({k[2] for k in cells}, key=lambda n: ({"ssnn-appc": 0, "px4-pos": 8, "ft-do": 9}.get(n, 1), n))
    print("| state rate (Hz) | jitter | " + " | ".join(names) + " |")
    print("|---|---|" + "---|" * len(names))
    for rate, jit in sorted({(k[0], k[1]) for k in cells}, key=lambda k: (-k[0], k[1])):
        row = []
        for n in names:
            runs = cells.get((rate, jit, n), [])
            ok = [r for r in runs if r["outcome"] == "tracked"]
            med = []
            for w in ("rms_position_10_30_m", "rms_position_40_60_m"):
                v = [x for x in (_f(r[w]) for r in ok) if x is not None]
                med.append(_fmt(statistics.median(v)) if v else "-")
            row.append(f"{len(ok)}/{len(runs)}" + (f" {med[0]} / {med[1]}" if ok else ""))
        print(f"| {rate:g} | {100 * jit:.0f}% | " + " | ".join(row) + " |")


def main(argv=None) -> int:
    args = list(argv if argv is not None else sys.argv[1:])
    as_wide = "--wide" in args
    folders = [Path(a) for a in args if a != "--wide"]
    cells = {}
    for f in folders:
        label = f" (fast step {f.name.split('-fast')[1] or '500'} Hz)" if "-fast" in f.name else \
            " (fast step 500 Hz, q 3)" if f.name.endswith("-map") else ""
        cells.update(rows_of(f, label))
    if as_wide:
        wide(cells)
        return 0
    def order(name: str) -> tuple:
        return ({"ssnn-appc": 1, "px4-pos": 2, "ft-do": 3}.get(name, 0), name)
    print("| state rate (Hz) | jitter | controller | tracked | RMS 10-30 median / worst | RMS 40-60 median / worst "
          "| saturated (median) |")
    print("|---|---|---|---|---|---|---|")
    for key in sorted(cells, key=lambda k: (-k[0], k[1], order(k[2]))):
        runs = cells[key]
        ok = [r for r in runs if r["outcome"] == "tracked"]
        others = sorted({r["outcome"] for r in runs} - {"tracked"})
        cols = []
        for w in ("rms_position_10_30_m", "rms_position_40_60_m"):
            v = [x for x in (_f(r[w]) for r in ok) if x is not None]
            cols.append(f"{_fmt(statistics.median(v))} / {_fmt(max(v))}" if v else "- / -")
        sat = statistics.median(_f(r["saturation_fraction"]) or 0.0 for r in runs)
        tracked = f"{len(ok)} of {len(runs)}" + (f" ({', '.join(others)})" if others else "")
        print(f"| {key[0]:g} | {100 * key[1]:.0f}% | {key[2]} | {tracked} | {cols[0]} | {cols[1]} | {100 * sat:.1f}% |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
