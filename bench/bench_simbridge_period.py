"""simbridge's own cost of one lockstep exchange at a 250 Hz state rate, in process (issue 19; not a test): the
plant steps a setpoint buys and the answer's estimate and fields, without the socket (the answer is recorded, not
sent), so the figure is the vehicle's CPU, not the scheduler's.

x500.toml, PX4, OFFBOARD, armed, airborne, a hover SET_ACTUATOR_CONTROL_TARGET (torque output) held, ``--periods``
exchanges after 200 of warm-up; each measurement a fresh process, for this checkout and ``--against DIR``
alternated (ABBA) ``--repeats`` times. Reported: CPU and wall us per exchange (median, range), the 1-min load.

Usage: python bench/bench_simbridge_period.py [--periods 5000] [--repeats 4] [--against /tmp/t19s-main]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import ROOT, child_json, finish, fmt, machine, stats  # noqa: E402

CHILD = r'''
import json, sys, time
from pathlib import Path
from offboard.mavlink.protocol import PX4Mode
from simbridge.autopilot.behaviours import OFFBOARD
from simbridge.autopilot.setpoints import KIND_ACTUATOR, Setpoint
from simbridge.bridge import SimBridge
from simbridge.options import BridgeOptions
root, periods = Path(sys.argv[1]), int(sys.argv[2])
o = BridgeOptions(config=root / "configs/airframes/x500.toml", overrides=("noise.state_rate_hz=250",), lockstep=True,
                  target=("127.0.0.1", 9), after_handover_s=0.0)
b = SimBridge(o)
ap, v = b.autopilot, b.vehicle
x = v.plant.x.copy(); x[2] = 5.0; v.plant.x = x
ap.armed = ap.took_off = True
ap.custom_mode = int(PX4Mode.OFFBOARD)
ap.behaviour = b._behaviour = OFFBOARD
ap.setpoint = Setpoint(KIND_ACTUATOR, 0.0, thrust=0.5917, torque_norm_frd=(0.0, 0.0, 0.0))
answers = []
b.link.send_state = lambda box, att, pos: answers.append(pos)
def run(n):
    for _ in range(n):
        ap.last_setpoint_s = ap.t
        b.lockstep_period()
run(200)
t0, c0 = time.perf_counter(), time.process_time()
run(periods)
wall, cpu = time.perf_counter() - t0, time.process_time() - c0
print(json.dumps({"cpu_us": 1e6 * cpu / periods, "wall_us": 1e6 * wall / periods, "steps": v.steps,
                  "last_answer": answers[-1]}))
'''


def measure(tree: Path, periods: int) -> dict:
    return child_json(CHILD, tree, periods)


def table(res: dict) -> str:
    lines = ["| code | runs | simbridge CPU us per exchange (median, range) | wall us (median) | 1-min load (range) |",
             "|---|---|---|---|---|"]
    for code, runs in res["runs"].items():
        c, w = stats([r["cpu_us"] for r in runs]), stats([r["wall_us"] for r in runs])
        loads = [r["load_1m"] for r in runs]
        lines.append(f"| {code} | {len(runs)} | {fmt(c['median'])} ({fmt(c['min'])}-{fmt(c['max'])}) | "
                     f"{fmt(w['median'])} | {min(loads):.2f}-{max(loads):.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--periods", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=4)
    ap.add_argument("--against", default="/tmp/t19s-main")
    ap.add_argument("--json", default=str(ROOT / "runs" / "bench" / "simbridge_period.json"))
    a = ap.parse_args(argv)
    trees = [(ROOT, "this"), (Path(a.against).resolve(), "baseline")]
    res = {"machine_before": machine(), "against": str(trees[1][0]), "runs": {}}
    for i in range(a.repeats):
        for tree, code in (trees if i % 2 == 0 else trees[::-1]):
            res["runs"].setdefault(code, []).append(measure(tree, a.periods))
    answers = {code: runs[0]["last_answer"] for code, runs in res["runs"].items()}
    res["same_answers"] = len({json.dumps(v) for v in answers.values()}) == 1
    print(f"the last answer of every code the same: {res['same_answers']}", file=sys.stderr)
    return finish(res, table, a.json)


if __name__ == "__main__":
    raise SystemExit(main())
