"""The real-time flight of tests/test_realistic_flights.py, flown N times (not a test: it asserts nothing).

    python bench/realtime_figure8.py --flights 8            # beside two CPU-bound processes, as the test flies it
    python bench/realtime_figure8.py --flights 4 --hogs 0   # on the machine as it is

Each flight: ``python -m offboard --sim`` (real time) with x500_autopilot.toml, the attitude output through
simbridge's stock PX4 loop, figure8, the realistic estimate, judged on the true flight (simbridge --truth), while
``--hogs`` busy Python loops (started and ended by their PID) compete for the cores. Then the same flight once in
lockstep, the test's reference. One row per flight: the outcome, RMS 10-30 / 40-60 s and their ratio to lockstep,
the largest error after 10 s, the follow monitor's events and largest roll / pitch residuals, the loop's rate, the
states it skipped, its deadline misses, the link delay (mean / largest) and the host's 1-min load at the start.
Real time is not repeatable: this is how the test's figures spread (docs/results/estimate.md "Real time").
"""

from __future__ import annotations

import argparse
import json
import sys
from contextlib import ExitStack
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import ROOT, CpuHog, machine, run_service, service_cmd, temp_dir  # noqa: E402

from offboard.report.truth import true_flight  # noqa: E402

CONFIG = ROOT / "configs" / "airframes" / "x500_autopilot.toml"


def fly(lockstep: bool, hogs: int) -> dict:
    load = machine()["load_1m"]
    with temp_dir("rt8") as tmp, ExitStack() as stack:
        for _ in range(0 if lockstep else hogs):
            stack.enter_context(CpuHog(limit_s=300.0))
        truth = Path(tmp) / "truth.csv"
        s = run_service(service_cmd(Path(tmp) / "run", "attitude", lockstep=lockstep, extra=[
            "--config", CONFIG, "--mission", "figure8", f"--sim-args=--truth {truth}"]), lost_ok=True)
        t = true_flight(Path(tmp) / "run", truth)
    fm = s["follow_monitor"]
    return {"load_1m": load, "truth": t, "events": fm["events"], "peak": fm["peak_residual"].get("attitude", {}),
            "loop_rate_hz": s.get("loop_rate_hz"), "states_skipped": s.get("states_skipped"),
            "deadline_misses": s.get("deadline_misses"), "latency": s.get("latency", {})}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--flights", type=int, default=8, help="real-time flights (default 8)")
    ap.add_argument("--hogs", type=int, default=2, help="CPU-bound processes beside each (default 2, as the test)")
    ap.add_argument("--json", type=Path, default=None, help="write every flight's figures here")
    a = ap.parse_args(argv)
    lock = fly(True, 0)["truth"]
    print(f"lockstep: {lock['outcome']}, RMS {lock['rms_10_30']:.3f} / {lock['rms_40_60']:.3f} m\n", flush=True)
    print("| flight | load | outcome | RMS 10-30 / 40-60 (m) | / lockstep | max after 10 s (m) | follow events | "
          "largest roll / pitch residual (rad) | loop (Hz) | skipped | misses | delay mean / max (ms) |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|", flush=True)
    rows = []
    for i in range(a.flights):
        r = fly(False, a.hogs)
        rows.append(r)
        t, lat, pk = r["truth"], r["latency"], r["peak"]
        ratio = " / ".join(f"{t[w] / lock[w]:.2f}x" if t[w] is not None and lock[w] else "-"
                           for w in ("rms_10_30", "rms_40_60"))
        rms = " / ".join("-" if t[w] is None else f"{t[w]:.3f}" for w in ("rms_10_30", "rms_40_60"))
        print(f"| {i} | {r['load_1m']:.2f} | {t['outcome']} | {rms} | {ratio} | {t['max_after_settle']:.3f} | "
              f"{len(r['events'])} | {pk.get('roll', 0):.3f} / {pk.get('pitch', 0):.3f} | {r['loop_rate_hz']:.0f} | "
              f"{r['states_skipped']} | {r['deadline_misses']} | {lat.get('delay_mean_ms', 0):.1f} / "
              f"{lat.get('delay_max_ms', 0):.0f} |", flush=True)
    if a.json:
        a.json.write_text(json.dumps({"lockstep": lock, "flights": rows}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
