"""Lockstep speed at a 250 Hz state rate, beside a baseline checkout measured in the same run (issue 19; not a test).

Each flight: ``python -m offboard --sim --lockstep --mission figure8 --set noise.state_rate_hz=250`` (the realistic
estimate, jitter 10 %: one exchange buys 4 ms of flight), to the mission's end:

  * torque   - ``--output torque --config configs/airframes/x500.toml`` (simbridge hands the torques to the plant);
  * attitude - ``--output attitude --config configs/airframes/x500_autopilot.toml`` (through the stock PX4 loop);

each with the controllers ``--controllers`` (ssnn-appc and px4-pos), from this checkout and from ``--against DIR``
(the baseline: e.g. ``git worktree add --detach /tmp/t19s-main main``), interleaved: every configuration of both
checkouts once per round, the order of the two alternating by round (ABBA), so the host's drift falls on both.

Reported per configuration over ``--repeats`` flights: the speed-up (flight s / wall s of the flight loop) median and
slowest; the per-exchange time (the step period between setpoints in the tlog, every exchange of every flight
pooled) median and p99; the service's CPU per exchange; the host's 1-min load before and after each flight (the
host is shared: say so beside every figure); whether the flight's controller.csv is byte for byte the baseline's.
Goal: 25x real time.

``--lockstep-cpu`` flies each configuration in each of the [service] lockstep_cpu modes named: "shared" (the
default: the pair on one CPU, taking turns), "split" (issue 19: a CPU each, each end spinning for the other's
datagram; this checkout only, when the baseline predates it), "any" (the scheduler's).

``--zenoh off on`` flies each of them also with Zenoh on (``on``: a peer session on a free loopback TCP port, no
scouting, as ``bench/bench_scale.py``'s; telemetry at the service's default rate): what a user's default flight,
which publishes, costs beside ``--no-zenoh`` (the default here, and every pass before 2026-12-25). Its rows say
"+zenoh" in the lockstep_cpu column.

Usage: python bench/bench_lockstep_250.py [--repeats N] [--against DIR] [--outputs torque attitude]
                                          [--controllers ssnn-appc px4-pos] [--lockstep-cpu shared split any]
                                          [--zenoh off on] [--json FILE]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (ROOT, finish, flight_figures, fmt, machine, run_service, service_cmd, stats, temp_dir,  # noqa: E402
                    tlog_setpoint_times_s, zenoh_config)

STATE_RATE_HZ = 250.0
GOAL_X = 25.0  # issue 19's goal: x real time at this state rate
CONFIGS = {"torque": "x500.toml", "attitude": "x500_autopilot.toml"}


def flight(output: str, controller: str, tree: Path, lockstep_cpu: str = "shared", zenoh: bool = False) -> dict:
    """One flight from the checkout ``tree`` (its own offboard and simbridge); ``lockstep_cpu``: [service]
    lockstep_cpu ("shared": the pair pinned to the idlest CPU, the default; "any": the scheduler's CPUs);
    ``zenoh``: publish on a loopback peer session (else ``--no-zenoh``)."""
    extra = ["--config", tree / "configs" / "airframes" / CONFIGS[output], "--mission", "figure8",
             "--controller", controller, "--set", f"noise.state_rate_hz={STATE_RATE_HZ:g}",
             "--set", f"service.lockstep_cpu={lockstep_cpu}"]
    load_before = os.getloadavg()[0]
    with temp_dir("lockstep250") as tmp:
        run = Path(tmp) / "run"
        zcfg = zenoh_config(Path(tmp)) if zenoh else None
        s = run_service(service_cmd(run, output, lockstep=True, zenoh=zcfg, extra=extra), env={"PYTHONPATH": str(tree)},
                        cwd=tree, lost_ok=True)
        f = flight_figures(s, run)
        t = tlog_setpoint_times_s(run / "flight.tlog")
        f["periods_us"] = (np.diff(t[-f["steps"]:]) * 1e6).tolist() if len(t) > 2 else []
        f["csv_sha256"] = hashlib.sha256((run / "controller.csv").read_bytes()).hexdigest()
    f.update(outcome=s.get("outcome"), load_before=round(load_before, 2), load_after=round(os.getloadavg()[0], 2),
             exchanges=s["setpoints_sent"], exit_code=s["exit_code"], cpu=s.get("lockstep_cpu"))
    f["service_cpu_us_per_exchange"] = 1e6 * s["cpu_s"] / f["steps"] if s.get("cpu_s") else None
    return f


def _modes(tree: Path) -> tuple:
    """The [service] lockstep_cpu modes the checkout ``tree`` knows (its config_schema's LOCKSTEP_CPUS)."""
    text = (tree / "offboard" / "config_schema.py").read_text()
    line = next((ln for ln in text.splitlines() if ln.startswith("LOCKSTEP_CPUS")), "")
    return tuple(m for m in ("shared", "any", "split") if f'"{m}"' in line)


def table(res: dict) -> str:
    lines = ["| output | controller | code | lockstep_cpu | flights | x real time (median / slowest) | flights >= 25x | us per exchange "
             "(median / p99, tlog) | service CPU us per exchange | 1-min load before -> after (range) | controller.csv "
             "= baseline's |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, runs in res["runs"].items():
        output, controller, code, mode = key.split("|")
        rt = stats([r["realtime_factor"] for r in runs])
        per = stats([p for r in runs for p in r["periods_us"]])
        cpu = stats([r["service_cpu_us_per_exchange"] for r in runs if r["service_cpu_us_per_exchange"]])
        lb, la = [r["load_before"] for r in runs], [r["load_after"] for r in runs]
        base = [r for k, rs in res["runs"].items() if k.startswith(f"{output}|{controller}|baseline|") for r in rs]
        same = "-" if code == "baseline" else (
            f"{sum(r['csv_sha256'] == base[0]['csv_sha256'] for r in runs)} of {len(runs)}" if base else "?")
        goal = sum(r["realtime_factor"] >= GOAL_X for r in runs)
        lines.append(f"| {output} | {controller} | {code} | {mode} | {len(runs)} | {fmt(rt['median'], 2)} / "
                     f"{fmt(rt['min'], 2)} | {goal} of {len(runs)} | {fmt(per['median'])} / {fmt(per['p99'])} | {fmt(cpu['median'])} | {min(lb):.2f}-{max(lb):.2f}"
                     f" -> {min(la):.2f}-{max(la):.2f} | {same} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--against", default="/tmp/t19s-main", help="the baseline checkout, flown interleaved")
    ap.add_argument("--outputs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--controllers", nargs="+", default=["ssnn-appc", "px4-pos"])
    ap.add_argument("--lockstep-cpu", nargs="+", default=["shared", "split"], choices=["shared", "split", "any"],
                    help="[service] lockstep_cpu modes to fly each configuration in (default: shared split; the "
                         "baseline flies split only if its checkout knows it)")
    ap.add_argument("--zenoh", nargs="+", default=["off"], choices=["off", "on"],
                    help="fly each configuration with Zenoh off (--no-zenoh, the default) and/or on (a loopback peer "
                         "session, no scouting)")
    ap.add_argument("--quick", action="store_true", help="one round")
    ap.add_argument("--json", default=str(ROOT / "runs" / "bench" / "lockstep_250.json"))
    a = ap.parse_args(argv)
    base = Path(a.against).resolve()
    if not (base / "offboard").is_dir():
        print(f"no checkout at {base} (git worktree add --detach {base} main)", file=sys.stderr)
        return 2
    res = {"machine_before": machine(), "against": str(base), "lockstep_cpu": a.lockstep_cpu, "zenoh": a.zenoh,
           "runs": {}}
    trees = [(ROOT, "this"), (base, "baseline")]
    knows = {code: set(_modes(tree)) for tree, code in trees}
    for i in range(1 if a.quick else a.repeats):  # every configuration of both checkouts once per round
        for output in a.outputs:
            for controller in a.controllers:
                flights = [(tree, code, cpu, z) for tree, code in trees for cpu in a.lockstep_cpu if cpu in knows[code]
                           for z in a.zenoh]
                for tree, code, cpu, z in (flights if i % 2 == 0 else flights[::-1]):
                    key = f"{output}|{controller}|{code}|{cpu}{'+zenoh' if z == 'on' else ''}"
                    r = flight(output, controller, tree, cpu, zenoh=z == "on")
                    res["runs"].setdefault(key, []).append(r)
                    print(f"round {i + 1} {key}: {r['realtime_factor']:.2f}x real time, load {r['load_before']} -> "
                          f"{r['load_after']}", file=sys.stderr)
    return finish(res, table, a.json)


if __name__ == "__main__":
    raise SystemExit(main())
