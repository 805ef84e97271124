"""simbridge's real-time streams as a ground station receives them (benchmark, not a test): how many messages a
second of wall time arrive against the rate asked, under the machine's load. The tests that once counted them
(tests/test_simbridge_hostile.py, tests/test_trust_simbridge.py, tests/test_foxglove.py, tests/test_service.py)
now check only that the streams go on and the rate the vehicle says it keeps; the count is this figure.

Usage: python bench/stream_rates.py [--seconds S] [--repeats N] [--quick] [--json FILE]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import bench_parser, finish, fmt, machine, stats  # noqa: E402

from simbridge.testing import SimbridgeProcess  # noqa: E402  (sets MAVLINK20 before pymavlink is imported)

from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
# message -> the rate asked (Hz): HEARTBEAT at 5 Hz (SET_MESSAGE_INTERVAL), HOME_POSITION at 20 Hz (--rate),
# LOCAL_POSITION_NED and ATTITUDE at their default 50 Hz
ASKED = {"HEARTBEAT": 5.0, "HOME_POSITION": 20.0, "LOCAL_POSITION_NED": 50.0, "ATTITUDE": 50.0}


def run(seconds: float) -> dict:
    """One simbridge, the rates above asked, ``seconds`` s of wall time collected: messages/s of each."""
    with SimbridgeProcess(["--no-disturbance", "--rate", "HOME_POSITION=20"]) as sb:
        ack = sb.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, 200_000)
        sb.recv("HEARTBEAT", 2.0)
        got = sb.collect(seconds, set(ASKED))
        sb.stop()
    counts = {name: sum(m.get_type() == name for m in got) for name in ASKED}
    return {"seconds": seconds, "heartbeat_5hz_accepted": ack is not None and ack.result == M.MAV_RESULT_ACCEPTED,
            "hz": {name: n / seconds for name, n in counts.items()}}


def table(res: dict) -> str:
    rows = [f"| simbridge, real time, {res['runs'][0]['seconds']:g} s of wall time each | asked Hz | received Hz "
            "(median, range) |", "|---|---|---|"]
    for name, asked in ASKED.items():
        hz = [r["hz"][name] for r in res["runs"]]
        rows.append(f"| {name} | {asked:g} | {fmt(stats(hz)['median'])} ({fmt(min(hz))}-{fmt(max(hz))}) |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = bench_parser(__doc__, "stream_rates.json", "one run of 3 s")
    ap.add_argument("--seconds", type=float, default=5.0, help="wall time collected per run (default 5)")
    ap.add_argument("--repeats", type=int, default=3, help="runs (default 3)")
    args = ap.parse_args(argv)
    seconds, repeats = (3.0, 1) if args.quick else (args.seconds, args.repeats)
    res = {"machine_before": machine(), "runs": []}
    for k in range(repeats):
        print(f"streams, run {k + 1}/{repeats} ...", file=sys.stderr)
        res["runs"].append(run(seconds))
    return finish(res, table, args.json)


if __name__ == "__main__":
    sys.exit(main())
