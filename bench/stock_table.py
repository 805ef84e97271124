"""docs/results/estimate.md "The stock loops with the observer, 20 seeds": per airframe file, the 20-seed table of
the stock-loop sweeps beside their noiseless twin (configs/sweeps/stock-figure8-*-20.toml, stock-missions-*-20.toml,
stock-noiseless-*.toml).

    python bench/stock_table.py runs/sweep-stock-figure8-x500-20 runs/sweep-stock-missions-x500-20 \\
        runs/sweep-stock-noiseless-x500

For every mission, output and controller: how many seeds end tracked (judged on the true flight, offline), the
median and worst RMS of the true position error over 10-30 s and 40-60 s of the tracked ones, the noiseless run, and
issue 19's bar for SSNN-APPC: 20 of 20 tracked, and in each window its median within 2x of the noiseless run ("2x")
or below px4-pos's median on the same seeds, over every px4-pos run (a handed-over run's RMS is up to its hand-over:
"px4-pos"); "no" where neither holds. A folder whose spec sets noise.profile=none is the noiseless twin.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import tomllib
from pathlib import Path

WINDOWS = ("rms_position_10_30_m", "rms_position_40_60_m")


def _f(v: str | None) -> float | None:
    return float(v) if v not in ("", None) else None


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def load(folders: list[Path]) -> tuple[list[dict], list[dict]]:
    """(realistic rows, noiseless rows), each row with its mission and output filled in from the spec."""
    real, clean = [], []
    for folder in folders:
        spec = tomllib.loads((folder / "spec.toml").read_text())["sweep"]
        noiseless = "noise.profile=none" in spec.get("set", [])
        for r in csv.DictReader(open(folder / "results.csv")):
            r.setdefault("scenario.mission", spec.get("mission", ""))
            r["scenario.mission"] = r["scenario.mission"] or spec.get("mission", "")
            (clean if noiseless else real).append(r)
    return real, clean


def _medians(rows: list[dict]) -> list[tuple[float | None, float | None]]:
    out = []
    for w in WINDOWS:
        vals = [v for v in (_f(r[w]) for r in rows) if v is not None]
        out.append((statistics.median(vals), max(vals)) if vals else (None, None))
    return out


def table(folders: list[Path]) -> list[str]:
    real, clean = load(folders)
    out = ["| mission | output | controller | tracked (realistic) | RMS 10-30 median / worst "
           "| RMS 40-60 median / worst | every run's median 10-30 / 40-60 | noiseless RMS 10-30 / 40-60 "
           "| median / noiseless | issue 19's bar |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    keys = list(dict.fromkeys((r["scenario.mission"], r["scenario.output"]) for r in real))
    controllers = list(dict.fromkeys(r["controller"] for r in real))
    for mission, output in keys:
        cell = {c: [r for r in real if (r["scenario.mission"], r["scenario.output"], r["controller"])
                    == (mission, output, c)] for c in controllers}
        px4 = _medians(cell.get("px4-pos", []))  # every px4-pos run, any outcome: what it flew on the same seeds
        for c in controllers:
            rows = cell[c]
            ok = [r for r in rows if r["outcome"] == "tracked"]
            others = sorted({r["outcome"] for r in rows} - {"tracked"})
            med = _medians(ok)
            every = _medians(rows)  # any outcome: a handed-over run's RMS up to its hand-over
            c0 = next((r for r in clean if (r["scenario.mission"], r["scenario.output"], r["controller"])
                       == (mission, output, c)), None)
            n = [(_f(c0[w]) if c0 and c0["outcome"] == "tracked" else None) for w in WINDOWS]
            ratios = [f"{m[0] / b:.2f}x" for m, b in zip(med, n) if m[0] is not None and b]
            clean_txt = f"{_fmt(n[0])} / {_fmt(n[1])}" if c0 and c0["outcome"] == "tracked" else (
                c0["outcome"] if c0 else "-")
            bar = ""
            if c == "ssnn-appc":  # per window: within 2x of the noiseless run ("2x"), or below px4-pos ("px4-pos")
                why = []
                for m, b, p in zip(med, n, px4):
                    if m[0] is None and not b:
                        continue
                    why.append("2x" if m[0] is not None and b and m[0] <= 2 * b else
                               "px4-pos" if m[0] is not None and p[0] is not None and m[0] < p[0] else "no")
                met = len(ok) == len(rows) and rows and "no" not in why
                bar = ("met" if met else "**NOT met**") + f" ({' / '.join(why)})"
            tracked = f"{len(ok)} of {len(rows)}" + (f" ({', '.join(others)})" if others else "")
            out.append(f"| {mission} | {output} | {c} | {tracked} | {_fmt(med[0][0])} / {_fmt(med[0][1])} | "
                       f"{_fmt(med[1][0])} / {_fmt(med[1][1])} | {_fmt(every[0][0])} / {_fmt(every[1][0])} | "
                       f"{clean_txt} | {' / '.join(ratios) or '-'} | {bar} |")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", type=Path, nargs="+", help="sweep folders of one airframe file (results.csv, spec.toml)")
    a = ap.parse_args(argv)
    print("\n".join(table(a.folders)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
