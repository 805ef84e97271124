"""simbridge in lockstep, alone (benchmark, not a test): the wall time of 10 s of flight under the hover controller
of tests/lockstep_hover.py (pymavlink's SET_ATTITUDE_TARGET, one frame a step, 1 kHz on the vehicle's clock), and
so its real-time factor. The test of that flight (tests/test_simbridge_px4.py) judges what the vehicle did; this
says how fast it went on this machine, under its load.

Usage: python bench/bench_lockstep_hover.py [--repeats N] [--quick] [--json FILE]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import ROOT, bench_parser, finish, fmt, machine, stats  # noqa: E402

sys.path.insert(0, str(ROOT / "tests"))
from lockstep_hover import SimbridgeProcess, fly_hover  # noqa: E402


def flight() -> dict:
    with SimbridgeProcess(["--lockstep", "--no-disturbance"]) as sb:
        f = fly_hover(sb)
    return {"flown_s": f.flown_ms / 1000.0, "wall_s": f.wall_s, "realtime_factor": f.flown_ms / 1000.0 / f.wall_s}


def table(res: dict) -> str:
    wall = [r["wall_s"] for r in res["runs"]]
    rows = ["| simbridge --lockstep, hover controller over pymavlink | runs | wall s for 10 s of flight "
            "(median, range) | real-time factor (median) |", "|---|---|---|---|",
            f"| 1 kHz, one frame a step | {len(wall)} | {fmt(stats(wall)['median'], 2)} ({fmt(min(wall), 2)}-"
            f"{fmt(max(wall), 2)}) | {fmt(stats(r['realtime_factor'] for r in res['runs'])['median'], 2)} |"]
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = bench_parser(__doc__, "bench_lockstep_hover.json", "one flight")
    ap.add_argument("--repeats", type=int, default=3, help="flights (default 3)")
    args = ap.parse_args(argv)
    res = {"machine_before": machine(), "runs": []}
    for k in range(1 if args.quick else args.repeats):
        print(f"lockstep hover flight {k + 1} ...", file=sys.stderr)
        res["runs"].append(flight())
    return finish(res, table, args.json)


if __name__ == "__main__":
    sys.exit(main())
