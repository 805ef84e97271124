"""Issue 19: the offline sweep's cells flown again over MAVLink in lockstep, 3 seeds each, judged on the true flight
(simbridge --truth), beside the same seeds' offline rows (not a test: it asserts nothing).

    python bench/lockstep_cells.py runs/sweep-stock-figure8-x500-20 runs/sweep-stock-missions-x500-20
    python bench/lockstep_cells.py runs/sweep-stock-missions-sih-20 --seeds 0 1 2 --controllers ssnn-appc px4-pos
    python bench/lockstep_cells.py runs/sweep-realistic-x500 --where noise.profile=realistic   # those cells only

For every cell of each sweep folder (its spec.toml's config, set and axes; results.csv's rows), every controller
asked for and every seed: the service with ``--sim --lockstep`` and the same file, personality, output, mission and
[noise] seed. A row gives both outcomes and RMS 10-30 / 40-60 s (offline: the sweep's row of that seed; lockstep:
the true flight), and the cell's 20-seed range offline. The two draw the estimate's noise in another order (offline
once per controller step, simbridge once per plant step), so they agree in distribution, not number for number.
OURS, "agrees": the same outcome as the offline seed, and each RMS inside the offline cell's range over its seeds
widened by a quarter either way (or within 0.01 m of it: a 0.5 cm cell). One JSON line per flight goes to --jsonl.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import ROOT, fmt, run_service, service_cmd, temp_dir  # noqa: E402

from offboard.report.truth import true_flight  # noqa: E402

FLAGS = {"simbridge.personality": "--personality", "scenario.output": "--output", "scenario.mission": "--mission"}
WINDOWS = (("rms_10_30", "rms_position_10_30_m"), ("rms_40_60", "rms_position_40_60_m"))


def _f(v) -> float | None:
    return float(v) if v not in ("", None) else None


def _fmt(v: float | None) -> str:
    return fmt(v, 3)


def _cell_range(cell_rows: list[dict], outcome: str, window: str) -> tuple[float, float] | None:
    """(min, max) of ``window`` over the offline cell's seeds that ended ``outcome``; None if none has it."""
    vals = [v for v in (_f(r[window]) for r in cell_rows if r["outcome"] == outcome) if v is not None]
    return (min(vals), max(vals)) if vals else None


def cells(folder: Path):
    """(config path, {key: value} of the cell, offline rows of the cell) for every cell of the sweep folder."""
    spec = tomllib.loads((folder / "spec.toml").read_text())
    sw = spec["sweep"]
    config = (ROOT / "configs" / "sweeps" / sw["config"]).resolve()
    fixed = dict(s.split("=", 1) for s in sw.get("set", []))
    if sw.get("mission"):
        fixed["scenario.mission"] = sw["mission"]
    axes = [a["key"] for a in spec.get("axis", [])]
    rows = list(csv.DictReader(open(folder / "results.csv")))
    seen = list(dict.fromkeys(tuple(r[k] for k in axes) for r in rows))
    for values in seen:
        keys = {**fixed, **dict(zip(axes, values))}
        yield config, keys, [r for r in rows if tuple(r[k] for k in axes) == values]


def fly(config: Path, keys: dict, controller: str, seed: int, tmp: Path) -> dict:
    extra = ["--config", config, "--controller", controller, "--set", f"noise.seed={seed}",
             f"--sim-args=--truth {tmp / 'truth.csv'}"]
    output = keys.get("scenario.output", "torque")
    for k, v in keys.items():
        if k in FLAGS and k != "scenario.output":
            extra += [FLAGS[k], v]
        elif k not in FLAGS:
            extra += ["--set", f"{k}={v}"]
    s = run_service(service_cmd(tmp / "run", output, lockstep=True, extra=extra), lost_ok=True)
    return {"service": s, "truth": true_flight(tmp / "run", tmp / "truth.csv")}


def _range_text(rng: tuple[float, float] | None) -> str:
    return f"{_fmt(rng[0])}-{_fmt(rng[1])}" if rng else "-"


def agrees(off: dict, lock: dict, cell_rows: list[dict]) -> bool:
    if lock["outcome"] != off["outcome"]:
        return False
    for w_lock, w_off in WINDOWS:
        rng, x = _cell_range(cell_rows, off["outcome"], w_off), lock[w_lock]
        if rng is None or x is None:
            continue
        lo, hi = rng
        if not (min(0.75 * lo, lo - 0.01) <= x <= max(1.25 * hi, hi + 0.01)):
            return False
    return True


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", type=Path, nargs="+", help="sweep folders (spec.toml, results.csv)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--controllers", nargs="+", default=["ssnn-appc", "px4-pos"])
    ap.add_argument("--jsonl", type=Path, default=None, help="append one JSON line per flight here")
    ap.add_argument("--where", action="append", default=[], metavar="KEY=VALUE",
                    help="only the cells whose KEY is VALUE, as results.csv writes it (repeatable; e.g. "
                         "noise.profile=realistic: a noiseless twin's cells are the same flight for every seed)")
    a = ap.parse_args(argv)
    where = dict(w.split("=", 1) for w in a.where)
    print("| file | mission | output | controller | seed | offline: outcome, RMS 10-30 / 40-60 | "
          "offline cell range 10-30 / 40-60 (seeds) | lockstep true: outcome, RMS 10-30 / 40-60 | agrees |\n"
          "|---|---|---|---|---|---|---|---|---|", flush=True)
    n = agree = 0
    t0 = time.monotonic()
    for folder in a.folders:
        for config, keys, rows in cells(folder):
            if any(str(keys.get(k, "")).strip('"') != v.strip('"') for k, v in where.items()):
                continue
            for c in a.controllers:
                crow = [r for r in rows if r["controller"] == c]
                for seed in a.seeds:
                    off = next((r for r in crow if int(r["repeat"]) == seed), None)
                    if off is None:
                        continue
                    with temp_dir("cells") as tmp:
                        got = fly(config, keys, c, seed, Path(tmp))
                    t = got["truth"]
                    ok = agrees(off, t, crow)
                    n, agree = n + 1, agree + ok
                    rng = [_range_text(_cell_range(crow, off["outcome"], w)) for _, w in WINDOWS]
                    output = keys.get("scenario.output", "torque")
                    print(f"| {config.stem} | {keys.get('scenario.mission')} | {output} | {c} | {seed} |"
                          f" {off['outcome']}, {_fmt(_f(off['rms_position_10_30_m']))} / "
                          f"{_fmt(_f(off['rms_position_40_60_m']))} | {rng[0]} / {rng[1]} ({len(crow)}) | "
                          f"{t['outcome']}, {_fmt(t['rms_10_30'])} / {_fmt(t['rms_40_60'])} | "
                          f"{'yes' if ok else '**no**'} |", flush=True)
                    if a.jsonl:
                        with open(a.jsonl, "a") as fh:
                            fh.write(json.dumps({"folder": str(folder), "config": config.name, **keys,
                                                 "controller": c, "seed": seed, "offline": off, "lockstep": t,
                                                 "service_outcome": got["service"]["outcome"], "agrees": ok}) + "\n")
    print(f"\n{agree} of {n} flights agree with their offline cell ({time.monotonic() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
