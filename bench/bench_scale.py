"""Scaling benchmark (not a test), lockstep at 1 kHz, torque output (issue 11):

  * Zenoh on and off: the same flight with telemetry published (a peer session on a free loopback port, no
    scouting) and without (``--no-zenoh``), alternated; the difference per step is what publishing costs the loop;
  * one, two and four vehicles at once (each a service with its own simbridge, on its own port): every
    vehicle's control steps per second while they all fly, and their sum (the machine's aggregate).

Usage: python bench/bench_scale.py [--duration S] [--repeats N] [--quick] [--json FILE]
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (bench_parser, finish, ROOT, fmt, flight_figures, machine, run_service, service_cmd, stats,  # noqa: E402
                    temp_dir, zenoh_config)


def zenoh_flight(duration_s: float, zenoh: bool) -> dict:
    with temp_dir("zenoh") as tmp:
        tmp = Path(tmp)
        cfg = zenoh_config(tmp) if zenoh else None
        s = run_service(service_cmd(tmp / "run", "torque", lockstep=True, duration_s=duration_s, zenoh=cfg))
        return {"zenoh": zenoh, **flight_figures(s, tmp / "run")}


def vehicles(n: int, duration_s: float) -> dict:
    """``n`` services with their sims, started together; each one's steps per second and their sum."""
    with temp_dir(f"fleet{n}") as tmp:
        tmp = Path(tmp)
        procs = []
        t0 = time.perf_counter()
        for k in range(n):
            cmd = service_cmd(tmp / f"v{k}", "torque", lockstep=True, duration_s=duration_s)
            procs.append(subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                          text=True))
        errs = []
        try:
            for p in procs:
                errs.append(p.communicate(timeout=900)[1])
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait(timeout=10)
        total = time.perf_counter() - t0
        rates = []
        for k, p in enumerate(procs):
            if p.returncode != 0:
                raise RuntimeError(f"vehicle {k}: exit {p.returncode}\n{errs[k][-2000:]}")
            s = json.loads((tmp / f"v{k}" / "summary.json").read_text())
            rates.append(s["loop_rate_hz"])
        return {"vehicles": n, "duration_s": duration_s, "steps_per_s_each": rates,
                "aggregate_steps_per_s": float(sum(rates)), "process_wall_s": total}


def table(res: dict) -> str:
    rows = ["| lockstep 1 kHz, torque | runs | us per step (median, range) | x real time |", "|---|---|---|---|"]
    for z in (False, True):
        xs = [r for r in res["zenoh"] if r["zenoh"] == z]
        if xs:
            us = [r["us_per_step"] for r in xs]
            rows.append(f"| Zenoh {'on (telemetry at 50 Hz, a peer session)' if z else 'off (--no-zenoh)'} | {len(xs)} | "
                        f"{fmt(stats(us)['median'])} ({fmt(min(us))}-{fmt(max(us))}) | "
                        f"{fmt(stats(r['realtime_factor'] for r in xs)['median'], 2)} |")
    rows += ["", "| vehicles at once (service + simbridge each) | steps/s each | aggregate control steps/s |",
             "|---|---|---|"]
    for r in res["fleet"]:
        rows.append(f"| {r['vehicles']} | {', '.join(fmt(x, 0) for x in r['steps_per_s_each'])} | "
                    f"{fmt(r['aggregate_steps_per_s'], 0)} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = bench_parser(__doc__, "bench_scale.json", "10 s flights, one pair")
    ap.add_argument("--duration", type=float, default=20.0, help="flight seconds of each run (default 20)")
    ap.add_argument("--repeats", type=int, default=2, help="Zenoh off/on pairs (default 2)")
    args = ap.parse_args(argv)
    duration, repeats = (10.0, 1) if args.quick else (args.duration, args.repeats)
    res = {"machine_before": machine(), "zenoh": [], "fleet": []}
    for r in range(repeats):
        for z in (False, True):
            print(f"Zenoh {'on' if z else 'off'}, run {r + 1}/{repeats} ...", file=sys.stderr)
            res["zenoh"].append(zenoh_flight(duration, z))
    for n in (1, 2, 4):
        print(f"{n} vehicle(s) at once ...", file=sys.stderr)
        res["fleet"].append(vehicles(n, duration))
    return finish(res, table, args.json)


if __name__ == "__main__":
    sys.exit(main())
