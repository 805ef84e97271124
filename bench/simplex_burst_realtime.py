"""The Simplex switch back in real time (not a test: the outcome depends on the real time the machine gives).

    python bench/simplex_burst_realtime.py                 # 3 real-time flights, attitude output
    python bench/simplex_burst_realtime.py --runs 3 --lockstep

The burst x5 of docs/results/stress-simplex.md (17.5-19.5 s), supervisor and Simplex on, 24 s over MAVLink (the
service and its built-in simbridge, PX4 personality). Per flight: the loop's mean rate (summary.json
``loop_rate_hz``), every switch (when, back when, why), the outcome, and the true error (simbridge --truth) at most
over 10-24 s and from 2 s after the last switch back. ``tests/test_simplex_burst.py`` asserts the same case in
lockstep and offline, where the machine's speed does not enter.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import run_service, service_cmd, temp_dir  # noqa: E402

from offboard.control.types import Reference  # noqa: E402
from offboard.model.scenario import PaperReference  # noqa: E402

SETS = ["supervisor.enabled=true", "simplex.enabled=true", "disturbance.burst_scale=5",
        "disturbance.burst_start_s=17.5", "disturbance.burst_duration_s=2"]


def true_error_m(truth: np.ndarray, t0_s: float, t1_s: float) -> float:
    """The largest true position error against (64) over [t0_s, t1_s) (truth.csv rows: t, p, ...), every 10th row."""
    ref, buf, worst = PaperReference(), Reference(), float("nan")
    for row in truth[(truth[:, 0] >= t0_s) & (truth[:, 0] < t1_s)][::10]:
        e = float(np.linalg.norm(row[1:4] - ref.sample(float(row[0]), buf).position_m))
        worst = e if not worst >= e else worst
    return worst


def fly(folder: Path, output: str, lockstep: bool) -> str:
    """One flight; its row of the table."""
    truth = folder / "truth.csv"
    extra = ["--mission", "paper", f"--sim-args=--truth {truth}"] + [a for kv in SETS for a in ("--set", kv)]
    s = run_service(service_cmd(folder / "run", output, lockstep, 24.0, extra=extra), lost_ok=True)
    tr = np.loadtxt(truth, delimiter=",", skiprows=1, ndmin=2) if truth.is_file() else np.zeros((0, 4))
    sw = s["safety_switches"]
    backs = [w["back_at_s"] for w in sw if w["back_at_s"] is not None]
    after = true_error_m(tr, backs[-1] + 2.0, 24.0) if backs else float("nan")
    switches = "; ".join(f"{w['at_s']:.2f}-{'end' if w['back_at_s'] is None else format(w['back_at_s'], '.2f')} "
                         f"({', '.join(w['reasons'])})" for w in sw)
    rate, handed = s.get("loop_rate_hz"), s["handed_over_at_s"]
    rate_txt = "-" if rate is None else f"{rate:.0f}"
    outcome = s["outcome"] + ("" if handed is None else f" at {handed:.2f} s")
    return f"| {rate_txt} | {switches or '-'} | {outcome} | {true_error_m(tr, 10.0, 24.0):.3f} | {after:.3f} |"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--output", default="attitude", choices=("torque", "attitude", "rates"))
    ap.add_argument("--lockstep", action="store_true", help="lockstep instead of real time")
    a = ap.parse_args(argv)
    print(f"{'lockstep' if a.lockstep else 'real time'}, {a.output} output, {a.runs} flights\n\n"
          "| mean loop (Hz) | switches (s, reasons) | outcome | true max error 10-24 s (m) | "
          "from 2 s after the switch back (m) |\n|---|---|---|---|---|")
    for _ in range(max(1, a.runs)):
        with temp_dir("simplex-burst-") as tmp:
            print(fly(Path(tmp), a.output, a.lockstep), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
