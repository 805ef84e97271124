"""Start-up benchmark (not a test): from launching ``python -m offboard --sim --lockstep`` to its first setpoint on
the wire (the tlog's first SET_ACTUATOR_CONTROL_TARGET), with the kernel cache warm and with a cold one (an empty
NUMBA_CACHE_DIR in a temporary folder, for the service and the simbridge it starts), several runs (issue 11).

Also what the service says it spent preparing the controller ("controller ... ready in N s").
Usage: python bench/bench_start.py [--warm N] [--cold N] [--quick] [--json FILE]
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (bench_parser, finish, fmt, machine, run_service, service_cmd, stats, temp_dir,  # noqa: E402
                    tlog_setpoint_times_s)

READY = re.compile(r"controller \S+ ready in ([0-9.]+) s")


def start(cold: bool) -> dict:
    with temp_dir("start") as tmp:
        tmp = Path(tmp)
        env = None
        if cold:
            cache = tmp / "empty-kernel-cache"
            cache.mkdir()
            env = {"NUMBA_CACHE_DIR": str(cache)}
        s = run_service(service_cmd(tmp / "run", "torque", lockstep=True, duration_s=1.0, quiet=False), env=env, timeout_s=600)
        first = tlog_setpoint_times_s(tmp / "run" / "flight.tlog")[0]
        m = READY.search(s["stderr"])
        return {"cold": cold, "to_first_setpoint_s": first - s["launch_unix_s"],
                "controller_ready_s": float(m.group(1)) if m else None, "process_wall_s": s["process_wall_s"]}


def table(res: dict) -> str:
    rows = ["| start | runs | launch to first setpoint s (median, range) | controller ready s (median) |",
            "|---|---|---|---|"]
    for cold in (False, True):
        xs = [r for r in res["runs"] if r["cold"] == cold]
        if xs:
            t = [r["to_first_setpoint_s"] for r in xs]
            rows.append(f"| {'cold (empty NUMBA_CACHE_DIR)' if cold else 'warm (kernel cache filled)'} | {len(xs)} | "
                        f"{fmt(stats(t)['median'], 2)} ({fmt(min(t), 2)}-{fmt(max(t), 2)}) | "
                        f"{fmt(stats(r['controller_ready_s'] for r in xs)['median'], 1)} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = bench_parser(__doc__, "bench_start.json", "2 warm runs, 1 cold")
    ap.add_argument("--warm", type=int, default=3, help="runs with the cache warm (default 3)")
    ap.add_argument("--cold", type=int, default=2, help="runs with an empty cache (default 2)")
    args = ap.parse_args(argv)
    warm, cold = (2, 1) if args.quick else (args.warm, args.cold)
    res = {"machine_before": machine(), "runs": []}
    start(False)  # fills the cache if it is empty (not counted)
    for k in range(max(warm, cold)):
        if k < warm:
            print(f"warm start {k + 1}/{warm} ...", file=sys.stderr)
            res["runs"].append(start(False))
        if k < cold:
            print(f"cold start {k + 1}/{cold} ...", file=sys.stderr)
            res["runs"].append(start(True))
    return finish(res, table, args.json)


if __name__ == "__main__":
    sys.exit(main())
