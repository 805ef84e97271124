"""docs/results/estimate.md "Realistic estimate": the per-cell table of the realistic sweeps (configs/sweeps/realistic-*.toml).

    python bench/realistic_table.py runs/sweep-realistic-x500 runs/sweep-realistic-sih ...

For every mission and controller of each sweep's results.csv: how many seeds end tracked (judged on the true
flight, offline), the median and worst RMS of the true position error over 10-30 s and 40-60 s, and the same file's
noiseless run (noise.profile = none: the 1 kHz truth) beside it, with the ratio median / noiseless. A run that did not
end tracked has no RMS in the median (its outcome is counted instead).
"""

from __future__ import annotations

import argparse
import csv
import statistics
from pathlib import Path


def _f(v: str) -> float | None:
    return float(v) if v not in ("", None) else None


def _fmt(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def table(folder: Path) -> list[str]:
    rows = list(csv.DictReader(open(folder / "results.csv")))
    name = folder.name.replace("sweep-realistic-", "")
    out = [f"**{name}**", "",
           "| mission | controller | tracked (realistic) | RMS 10-30 median / worst | RMS 40-60 median / worst "
           "| noiseless RMS 10-30 / 40-60 | median / noiseless |",
           "|---|---|---|---|---|---|---|"]
    missions = list(dict.fromkeys(r["scenario.mission"] for r in rows))
    controllers = list(dict.fromkeys(r["controller"] for r in rows))
    for m in missions:
        for c in controllers:
            real = [r for r in rows if r["scenario.mission"] == m and r["controller"] == c
                    and r["noise.profile"] == "realistic"]
            clean = [r for r in rows if r["scenario.mission"] == m and r["controller"] == c
                     and r["noise.profile"] == "none"]
            ok = [r for r in real if r["outcome"] == "tracked"]
            others = sorted({r["outcome"] for r in real} - {"tracked"})
            cols = []
            for w in ("rms_position_10_30_m", "rms_position_40_60_m"):
                vals = [v for v in (_f(r[w]) for r in ok) if v is not None]
                cols.append((statistics.median(vals), max(vals)) if vals else (None, None))
            c0 = clean[0] if clean else None
            n10 = _f(c0["rms_position_10_30_m"]) if c0 and c0["outcome"] == "tracked" else None
            n40 = _f(c0["rms_position_40_60_m"]) if c0 and c0["outcome"] == "tracked" else None
            ratio = "-" if cols[0][0] is None or not n10 else f"{cols[0][0] / n10:.2f}x"
            if cols[1][0] is not None and n40:
                ratio += f" / {cols[1][0] / n40:.2f}x"
            clean_txt = (f"{_fmt(n10)} / {_fmt(n40)}" if c0 and c0["outcome"] == "tracked"
                         else (c0["outcome"] if c0 else "-"))
            tracked = f"{len(ok)} of {len(real)}" + (f" ({', '.join(others)})" if others else "")
            out.append(f"| {m} | {c} | {tracked} | {_fmt(cols[0][0])} / {_fmt(cols[0][1])} | "
                       f"{_fmt(cols[1][0])} / {_fmt(cols[1][1])} | {clean_txt} | {ratio} |")
    return out + [""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="+", type=Path)
    a = ap.parse_args(argv)
    for f in a.folders:
        print("\n".join(table(f)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
