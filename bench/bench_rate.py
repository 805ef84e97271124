"""Lockstep speed at the autopilot's state rate (issue 19; not a test): how much faster than real time a lockstep
flight runs when each exchange buys one estimate period (4 ms at 250 Hz), not 1 ms.

  * rate R Hz - ``python -m offboard --sim --lockstep --output torque --config configs/airframes/x500.toml
                --set noise.state_rate_hz=R`` (the realistic estimate; jitter 10 %), figure8 to the land marker;
  * baseline  - the same file at 1 kHz with no estimate error (``noise.profile=none``), in the same run, interleaved
                (the host's speed drifts within minutes: only figures of one run compare).

Each configuration is flown in each ``--lockstep-cpu`` mode ([service] lockstep_cpu; default both): "shared" (the
default: the pair on one CPU, taking turns) and "split" (a CPU each, both spinning: issue 19's option for a machine
with two CPUs to spare).

Reported per configuration over ``--repeats`` flights: the median and p99 of the real-time factor (simulated over
wall seconds of the flight) and of the us per exchange, how many flights reached 25x, and the service's own RMS.
Goal: 25x real time at 250 Hz.
``--against DIR`` flies every configuration also from another checkout (e.g. ``git archive REV | tar -x -C DIR``),
interleaved in the same rounds: a before / after of one run.
Usage: python bench/bench_rate.py [--repeats N] [--rates 250 100] [--lockstep-cpu shared split] [--against DIR]
                                  [--json FILE]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (bench_parser, ROOT, finish, flight_figures, fmt, machine, run_service, service_cmd, stats,  # noqa: E402
                    temp_dir)

GOAL_X = 25.0  # issue 19's goal at 250 Hz (x real time)


def flight(rate_hz: float | None, tree: Path | None = None, lockstep_cpu: str = "shared") -> dict:
    """One flight; ``tree``: from that checkout (its own offboard and simbridge), else this one; ``lockstep_cpu``:
    [service] lockstep_cpu."""
    root = ROOT if tree is None else tree
    extra = ["--config", root / "configs" / "airframes" / "x500.toml", "--mission", "figure8", "--set",
             "noise.profile=none" if rate_hz is None else f"noise.state_rate_hz={rate_hz:g}",
             "--set", f"service.lockstep_cpu={lockstep_cpu}"]
    env = None if tree is None else {"PYTHONPATH": str(tree)}
    with temp_dir("rate") as tmp:
        s = run_service(service_cmd(Path(tmp) / "run", "torque", lockstep=True, extra=extra), env=env, cwd=root)
        f = flight_figures(s, Path(tmp) / "run")
    return f


def table(res: dict) -> str:
    lines = ["| state rate | flights | real time x (median / slowest) | flights >= 25x | us per exchange (median / p99) "
             "| wall s (median) | RMS 10-30 / 40-60 (m, the service's) |", "|---|---|---|---|---|---|---|"]
    for label, runs in res["runs"].items():
        rt = stats([r["realtime_factor"] for r in runs])
        us = stats([r["us_per_step"] for r in runs])
        wall = stats([r["wall_s"] for r in runs])
        rms = runs[0]["rms_position_m"]
        goal = sum(r["realtime_factor"] >= GOAL_X for r in runs)
        lines.append(f"| {label} | {len(runs)} | {fmt(rt['median'])} / {fmt(rt['min'])} | {goal} of {len(runs)} | "
                     f"{fmt(us['median'])} / "
                     f"{fmt(us['p99'])} | {fmt(wall['median'])} | {fmt(rms.get('10-30'), 4)} / "
                     f"{fmt(rms.get('40-60'), 4)} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = bench_parser(__doc__, "bench/rate.json", "one flight each")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rates", type=float, nargs="+", default=[250.0, 100.0])
    ap.add_argument("--against", default=None, help="another checkout to fly beside this one (before / after)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the 1 kHz truth flights")
    ap.add_argument("--lockstep-cpu", nargs="+", default=["shared", "split"], choices=["shared", "split", "any"],
                    help="[service] lockstep_cpu modes to fly each configuration in (default: shared split)")
    a = ap.parse_args(argv)
    repeats = 1 if a.quick else a.repeats
    res = {"machine_before": machine(), "runs": {}}
    confs = [(f"{r:g} Hz (realistic), {m}", r, m) for m in a.lockstep_cpu for r in a.rates] + (
        [] if a.no_baseline else [(f"1 kHz truth (baseline), {m}", None, m) for m in a.lockstep_cpu])
    trees = [(None, "")] + ([(Path(a.against).resolve(), f", {Path(a.against).name}")] if a.against else [])
    for _ in range(repeats):  # interleaved: every configuration once per round
        for tree, suffix in trees:
            for label, rate, mode in confs:
                key = label + suffix
                res["runs"].setdefault(key, []).append(flight(rate, tree, mode))
                print(f"{key}: {res['runs'][key][-1]['realtime_factor']:.1f}x real time", file=sys.stderr)
    return finish(res, table, a.json)


if __name__ == "__main__":
    raise SystemExit(main())
