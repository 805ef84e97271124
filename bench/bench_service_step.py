"""The service's own compute per lockstep step at a 250 Hz state rate, in process (issue 19; not a test): what the
flight loop does between reading a state and sending its setpoint, without the socket, so the figure is the
service's CPU, not the scheduler's.

x500.toml, ``noise.state_rate_hz=250`` (the realistic profile's [estimator]: ssnn-appc behind its Kalman front end),
torque output, the mission figure8 from hover; each step: the reference sampled (``MissionReference.sample``), the
controller's ``update``, the supervisor's ``step``, the encoder's ``encode`` and the recorder's ``add`` (a bounded
recorder, rows at 100 Hz of vehicle time, as the service's), on a state that follows the reference with a small
offset (no plant: the vehicle is not what is measured). ``--steps`` steps after 500 of warm-up; each measurement a
fresh process, for this checkout and ``--against DIR`` alternated (ABBA) ``--repeats`` times. Reported: CPU us per
step (``time.process_time``; median, range) per controller, the 1-min load.

Usage: python bench/bench_service_step.py [--steps 5000] [--repeats 5] [--against /tmp/s19-main]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import ROOT, child_json, finish, fmt, machine, stats  # noqa: E402

CHILD = r'''
import json, math, sys, tempfile, time
from pathlib import Path
import numpy as np
from offboard.config import load_config
from offboard.control.registry import make_controller, warm_up
from offboard.control.types import Reference, VehicleState
from offboard.mission import builtin_mission, start_mission
from offboard.recorder import FlightRecorder
from offboard.setpoints import OutputMode, SetpointEncoder
from offboard.supervisor import Supervisor
root, name, steps = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
cfg = load_config(root / "configs/airframes/x500.toml", ["noise.state_rate_hz=250"])
dt = 0.004
ctrl = make_controller(name, cfg, dt)
warm_up(ctrl)
st, ref = VehicleState(), Reference()
st.position_m[:] = (0.0, 0.0, 2.0)
source = start_mission(builtin_mission("figure8"), cfg, 0.0, st.position_m, st.velocity_m_s, 0.0)
enc = SetpointEncoder(OutputMode.TORQUE, cfg.model, cfg.setpoint, cfg.tuning)
sup = Supervisor(cfg, ctrl, channels_sent=(True, True, True, True))
sup.start(source.plan.origin_m)
tmp = Path(tempfile.mkdtemp(prefix="service-step-"))
rec = FlightRecorder(0, cfg.scenario.log_decimation, ctrl.internals, spool=tmp / "controller.csv.part", cfg=cfg,
                     log_period_s=cfg.scenario.log_decimation * cfg.scenario.dt_s)
def run(k0, n):
    for k in range(k0, k0 + n):
        t = k * dt
        source.sample(t, ref)
        st.position_m[:] = ref.position_m
        st.position_m[0] += 0.01 * math.sin(3.0 * t)
        st.velocity_m_s[:] = ref.velocity_m_s
        out = ctrl.update(t, st, ref)
        sup.step(t, st, ref, out)
        enc.encode(int(1000 * t), out, st)
        rec.add(t, st, ref, out, 1000)
run(0, 500)
c0 = time.process_time()
run(500, steps)
cpu = time.process_time() - c0
rec.discard()
print(json.dumps({"cpu_us": 1e6 * cpu / steps, "thrust_N": float(ctrl.update(steps * dt, st, ref).thrust_N)}))
'''


def table(res: dict) -> str:
    lines = ["| controller | code | runs | service CPU us per step (median, range) | 1-min load (range) |",
             "|---|---|---|---|---|"]
    for key, runs in res["runs"].items():
        controller, code = key.split("|")
        c = stats([r["cpu_us"] for r in runs])
        loads = [r["load_1m"] for r in runs]
        lines.append(f"| {controller} | {code} | {len(runs)} | {fmt(c['median'])} ({fmt(c['min'])}-{fmt(c['max'])})"
                     f" | {min(loads):.2f}-{max(loads):.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--against", default="/tmp/s19-main", help="the baseline checkout, measured alternately")
    ap.add_argument("--controllers", nargs="+", default=["ssnn-appc", "px4-pos"])
    ap.add_argument("--json", default=str(ROOT / "runs" / "bench" / "service_step.json"))
    a = ap.parse_args(argv)
    base = Path(a.against).resolve()
    if not (base / "offboard").is_dir():
        print(f"no checkout at {base} (git worktree add --detach {base} main)", file=sys.stderr)
        return 2
    res = {"machine_before": machine(), "against": str(base), "steps": a.steps, "runs": {}}
    trees = [(ROOT, "this"), (base, "baseline")]
    for i in range(a.repeats):
        for controller in a.controllers:
            for tree, code in (trees if i % 2 == 0 else trees[::-1]):
                r = child_json(CHILD, tree, controller, a.steps)
                res["runs"].setdefault(f"{controller}|{code}", []).append(r)
                print(f"round {i + 1} {controller} {code}: {r['cpu_us']:.1f} us, load {r['load_1m']}",
                      file=sys.stderr)
    return finish(res, table, a.json)


if __name__ == "__main__":
    raise SystemExit(main())
