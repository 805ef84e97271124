"""The x5-burst grid of the Simplex switch (not a test; docs/results/stress-simplex.md section 5): the paper frame, the
whole (65) times SCALE for 2 s from START, supervisor and Simplex on, each with [simplex]
safety_observer_bandwidth_rad_s 0 (px4-pos as it ships) and the given bandwidth, torque and attitude outputs,
offline, to START + 8 s. One line per run: scale, start, bandwidth, output, outcome, hand-over time, max error (m), the
switches after 10 s (to, back).

Usage: python bench/simplex_burst_grid.py [--bandwidth 5] [--scales 4 5 6] [--starts 16.5 17.5 18.5]
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.config import load_config  # noqa: E402
from offboard.runlog import summarize  # noqa: E402
from offboard.sim import run_simulation  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bandwidth", type=float, default=5.0, help="the observer's bandwidth beside 0 (rad/s)")
    ap.add_argument("--scales", type=float, nargs="+", default=[4.0, 5.0, 6.0])
    ap.add_argument("--starts", type=float, nargs="+", default=[16.5, 17.5, 18.5])
    a = ap.parse_args(argv)
    paper = ROOT / "configs" / "paper.toml"
    for scale, start, bw, output in itertools.product(a.scales, a.starts, (0.0, a.bandwidth), ("torque", "attitude")):
        sets = [f"disturbance.burst_scale={scale}", f"disturbance.burst_start_s={start}",
                "disturbance.burst_duration_s=2", "supervisor.enabled=true", "simplex.enabled=true",
                f"simplex.safety_observer_bandwidth_rad_s={bw}", f"scenario.output={output}"]
        s = summarize(run_simulation(load_config(paper, sets), "ssnn-appc", start + 8.0, progress=False))
        sw = [(w["at_s"], w["back_at_s"]) for w in s["safety_switches"] if w["at_s"] > 10]
        print(scale, start, bw, output, s["outcome"], s["handed_over_at_s"], round(s["max_position_error_m"], 3), sw,
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
