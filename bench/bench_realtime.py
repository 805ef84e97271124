"""Real-time benchmark (not a test): the service flying simbridge against the wall clock at 1 kHz (attitude output,
the real-time default), the step period's p50 / p99 / max (from the tlog's setpoint times) and the deadline misses
(a state later than 1.5 periods, summary.json), over a 60 s flight with the machine as it is ("idle": nothing of
ours beside it) and beside one CPU-bound process started for the purpose and ended by its PID (issue 11).

Usage: python bench/bench_realtime.py [--duration S] [--quick] [--json FILE]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (bench_parser, finish, CpuHog, fmt, machine, run_service, service_cmd, stats, temp_dir,  # noqa: E402
                    tlog_setpoint_times_s)


def flight(duration_s: float, hog: bool) -> dict:
    load_before = machine()["load_1m"]
    with temp_dir("rt") as tmp:
        cmd = service_cmd(Path(tmp), "attitude", lockstep=False, duration_s=duration_s)
        if hog:
            with CpuHog(limit_s=duration_s + 120.0):
                s = run_service(cmd, lost_ok=True)
        else:
            s = run_service(cmd, lost_ok=True)
        steps = int(round(s["loop_rate_hz"] * s["wall_s"]))
        periods_ms = np.diff(tlog_setpoint_times_s(Path(tmp) / "flight.tlog")[-steps:]) * 1e3
        per = stats(periods_ms)
        return {"beside_cpu_hog": hog, "duration_s": duration_s, "steps": steps, "loop_rate_hz": s["loop_rate_hz"],
                "deadline_misses": s["deadline_misses"], "states_skipped": s["states_skipped"],
                "period_p50_ms": per["median"], "period_p99_ms": per["p99"], "period_max_ms": per["max"],
                "late_over_2ms": int((periods_ms > 2.0).sum()), "rms_position_m": s["rms_position_m"],
                "outcome": s.get("outcome"), "flown_s": s.get("sim_s"), "stop_reason": s.get("stop_reason"),
                "service_cpu_fraction": s["cpu_s"] / s["wall_s"] if s.get("cpu_s") else None,
                "load_1m_before": load_before, "load_1m_after": machine()["load_1m"]}


def table(res: dict) -> str:
    rows = ["| real time, 1 kHz, attitude output | flown s | outcome | loop Hz | step period p50 / p99 / max ms | "
            "deadline misses | periods > 2 ms | 1-min load before -> after |", "|---|---|---|---|---|---|---|---|"]
    for r in res["runs"]:
        rows.append(f"| {'beside one CPU-bound process' if r['beside_cpu_hog'] else 'machine as it is'} | "
                    f"{fmt(r['flown_s'], 1)} of {r['duration_s']:g} | {r['outcome']} | {fmt(r['loop_rate_hz'], 0)} | "
                    f"{fmt(r['period_p50_ms'], 3)} / "
                    f"{fmt(r['period_p99_ms'], 3)} / {fmt(r['period_max_ms'], 1)} | {r['deadline_misses']} | "
                    f"{r['late_over_2ms']} | {r['load_1m_before']} -> {r['load_1m_after']} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = bench_parser(__doc__, "bench_realtime.json", "15 s flights")
    ap.add_argument("--duration", type=float, default=60.0, help="flight seconds of each run (default 60)")
    args = ap.parse_args(argv)
    duration = 15.0 if args.quick else args.duration
    res = {"machine_before": machine(), "runs": []}
    for hog in (False, True):
        print(f"real time {duration:g} s{' beside a CPU-bound process' if hog else ''} ...", file=sys.stderr)
        res["runs"].append(flight(duration, hog))
    return finish(res, table, args.json)


if __name__ == "__main__":
    sys.exit(main())
