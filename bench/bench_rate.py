"""Lockstep speed at the autopilot's state rate (issue 19; not a test): how much faster than real time a lockstep
flight runs when each exchange buys one estimate period (4 ms at 250 Hz), not 1 ms.

  * rate R Hz - ``python -m offboard --sim --lockstep --output torque --config configs/airframes/x500.toml
                --set noise.state_rate_hz=R`` (the realistic estimate; jitter 10 %), figure8 to the land marker;
  * baseline  - the same file at 1 kHz with no estimate error (``noise.profile=none``), in the same run, interleaved
                (the host's speed drifts within minutes: only figures of one run compare).

Reported per configuration over ``--repeats`` flights: the median and p99 of the real-time factor (simulated over
wall seconds of the flight) and of the us per exchange, and the service's own RMS. Goal: 25x real time at 250 Hz.
Usage: python bench/bench_rate.py [--repeats N] [--rates 250 100] [--json FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import ROOT, finish, flight_figures, fmt, machine, run_service, service_cmd, stats, temp_dir  # noqa: E402

X500 = ROOT / "configs" / "airframes" / "x500.toml"


def flight(rate_hz: float | None) -> dict:
    extra = ["--config", X500, "--mission", "figure8", "--set",
             "noise.profile=none" if rate_hz is None else f"noise.state_rate_hz={rate_hz:g}"]
    with temp_dir("rate") as tmp:
        s = run_service(service_cmd(Path(tmp) / "run", "torque", lockstep=True, extra=extra))
        return flight_figures(s, Path(tmp) / "run")


def table(res: dict) -> str:
    lines = ["| state rate | flights | real time x (median / slowest) | us per exchange (median / p99) | wall s "
             "(median) | RMS 10-30 / 40-60 (m, the service's) |", "|---|---|---|---|---|---|"]
    for label, runs in res["runs"].items():
        rt = stats([r["realtime_factor"] for r in runs])
        us = stats([r["us_per_step"] for r in runs])
        wall = stats([r["wall_s"] for r in runs])
        rms = runs[0]["rms_position_m"]
        lines.append(f"| {label} | {len(runs)} | {fmt(rt['median'])} / {fmt(rt['min'])} | {fmt(us['median'])} / "
                     f"{fmt(us['p99'])} | {fmt(wall['median'])} | {fmt(rms.get('10-30'), 4)} / "
                     f"{fmt(rms.get('40-60'), 4)} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rates", type=float, nargs="+", default=[250.0, 100.0])
    ap.add_argument("--quick", action="store_true", help="one flight each")
    ap.add_argument("--json", default=str(ROOT / "runs" / "bench" / "rate.json"))
    a = ap.parse_args(argv)
    repeats = 1 if a.quick else a.repeats
    res = {"machine_before": machine(), "runs": {}}
    labels = [f"{r:g} Hz (realistic)" for r in a.rates] + ["1 kHz truth (baseline)"]
    for _ in range(repeats):  # interleaved: every configuration once per round
        for label, rate in zip(labels, list(a.rates) + [None]):
            res["runs"].setdefault(label, []).append(flight(rate))
            print(f"{label}: {res['runs'][label][-1]['realtime_factor']:.1f}x real time", file=sys.stderr)
    return finish(res, table, a.json)


if __name__ == "__main__":
    raise SystemExit(main())
