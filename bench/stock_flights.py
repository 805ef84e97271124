"""The table "Stock autopilot dynamics" of docs/results/stock-loops.md: figure8 flown by the service through simbridge's stock inner loops,

    python -m offboard --sim [--lockstep] --personality P --config configs/airframes/F_autopilot.toml \\
        --output O --mission figure8

for every airframe overlay x personality x output x clock, printed as Markdown rows (with the 1-min load at the
start of each run: real-time rows depend on it on a shared machine).

    python bench/stock_flights.py                      # everything (24 flights, about 25 min)
    python bench/stock_flights.py --clock lockstep     # one clock
    python bench/stock_flights.py --frames x500 --personalities px4 --outputs attitude

Columns: RMS of the position error norm (m) over 10-30 s and 40-60 s (the flight ends at the land marker,
53.7 s), max after 10 s (what ``tracked`` judges), envelope violations, the share of steps with any of the
controller's own channels saturated, the flight's wall time. Runs are sequential: two real-time flights at once
would each see the other's load.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from offboard.mavlink.udp import free_port  # noqa: E402  (the one free-port helper)

FRAMES = {"x500": "x500_autopilot.toml", "sih": "sih_autopilot.toml", "ardupilot-quad": "ardupilot_quad_autopilot.toml"}
PERSONALITIES = ("px4", "ardupilot")
OUTPUTS = ("attitude", "rates")
CLOCKS = ("lockstep", "real time")
TIMEOUT_S = 600.0  # one flight: 54 s of flight plus take-off and landing; lockstep is faster




def fly(frame: str, personality: str, output: str, clock: str, out: Path) -> dict:
    """One service flight against the built-in sim; its summary plus the exit code and wall time."""
    args = [sys.executable, "-m", "offboard", "--sim", "--personality", personality, "--config",
            str(ROOT / "configs" / "airframes" / FRAMES[frame]), "--output", output, "--mission", "figure8",
            "--out", str(out), "--no-zenoh", "--udp", str(free_port())] + (["--lockstep"] if clock == "lockstep" else [])
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S)
    wall = time.monotonic() - t0
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    return {"code": proc.returncode, "wall_s": wall, "load": load, "summary": summary,
            "stderr_tail": proc.stderr[-400:]}


def _f(x, fmt="{:.3f}") -> str:
    return "-" if x is None else fmt.format(x)


def row(frame: str, personality: str, output: str, clock: str, r: dict) -> str:
    s = r["summary"]
    rms = s.get("rms_position_m", {})
    outcome = s.get("outcome", f"exit {r['code']}")
    if s.get("handed_over_at_s") is not None:
        outcome += f" at {s['handed_over_at_s']:.1f} s ({s.get('handover_reason', '').partition(':')[0]})"
    elif s.get("lost_at_s") is not None:
        outcome += f" at {s['lost_at_s']:.1f} s"
    sim_s = s.get("sim_s")
    if outcome.startswith("tracked") and sim_s is not None and sim_s < 50.0:  # ended before the land marker
        outcome = f"ended at {sim_s:.1f} s: {s.get('stop_reason', '?')}"
    return (f"| {frame} | {personality} | {output} | {clock} | {outcome} | {_f(rms.get('10-30'))} | "
            f"{_f(rms.get('40-60'))} | {_f(s.get('max_position_error_m'))} | {s.get('envelope_violations', '-')} | "
            f"{_f(s.get('saturation_fraction'), '{:.1%}')} | {r['wall_s']:.0f} | {r['load']:.1f} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", nargs="+", choices=sorted(FRAMES), default=list(FRAMES))
    ap.add_argument("--personalities", nargs="+", choices=PERSONALITIES, default=list(PERSONALITIES))
    ap.add_argument("--outputs", nargs="+", choices=OUTPUTS, default=list(OUTPUTS))
    ap.add_argument("--clock", choices=CLOCKS, action="append", help="lockstep and/or 'real time' (default both)")
    args = ap.parse_args(argv)
    clocks = args.clock or list(CLOCKS)
    commit = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True).stdout.strip()
    print(f"commit {commit}", file=sys.stderr)
    print("| airframe | autopilot | output | clock | outcome | RMS 10-30 | RMS 40-60 | max 10-end | viol | sat | "
          "wall s | load |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    bad = 0
    with tempfile.TemporaryDirectory(prefix="stock-flights-") as tmp:
        for clock in clocks:
            for frame in args.frames:
                for personality in args.personalities:
                    for output in args.outputs:
                        out = Path(tmp) / f"{frame}-{personality}-{output}-{clock.replace(' ', '')}"
                        r = fly(frame, personality, output, clock, out)
                        print(row(frame, personality, output, clock, r), flush=True)
                        if r["summary"].get("outcome") != "tracked" or r["summary"].get("sim_s", 0) < 50:
                            bad += 1
                            print(r["stderr_tail"], file=sys.stderr)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
