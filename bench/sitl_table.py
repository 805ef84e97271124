"""The real-SITL comparison table (docs/results/sitl.md): ssnn-appc, px4-pos and the autopilot's own position
controller on the same missions, against ArduCopter SITL and PX4 SIH, judged by the simulator's truth.

One SITL per autopilot (tests/sitl.py: a fresh folder, a free port, ended by its PID), started, waited for, then
every flight of the list in turn from the ground (each ends landed and disarmed, so the next starts on the
ground again). A flight is ``CONTROLLER:OUTPUT:MISSION`` for the service (``python -m offboard --udp PORT
--controller C --output O --mission M --config CONFIG --no-zenoh --out RUN``) or ``own:-:MISSION`` for the
autopilot's own position controller (tests/sitl_yardstick.py). One JSON line per flight (with how the service's
loop kept up: tests/sitl_verdict.py ``loop_health``), then the table rows. No flights given: :data:`ALL`, the
whole matrix, of which the tests (tests/test_sitl_*.py) fly only three.

    nice -n 5 python bench/sitl_table.py --autopilot arducopter --speedup 5 \
        ssnn-appc:attitude:figure8 px4-pos:attitude:figure8 own:-:figure8
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

import sitl  # noqa: E402
import sitl_verdict  # noqa: E402
import sitl_yardstick  # noqa: E402

CONFIGS = {"arducopter": "configs/airframes/ardupilot_quad_autopilot.toml", "px4": "configs/airframes/sih_autopilot.toml"}
FLIGHT_TIMEOUT_S = 300.0  # wall, per flight
ALL = tuple(f"{c}:{o}:{m}" for m in ("figure8", "square") for c, o in (
    ("ssnn-appc", "attitude"), ("px4-pos", "attitude"), ("own", "-"), ("ssnn-appc", "rates"), ("px4-pos", "rates")))


def service_cmd(port: int, controller: str, output: str, mission: str, config: str, run: Path,
                sets: tuple = ()) -> list[str]:
    return [sys.executable, "-m", "offboard", "--udp", str(port), "--config", config, "--controller", controller,
            "--output", output, "--mission", mission, "--no-zenoh", "--out", str(run),
            *[a for kv in sets for a in ("--set", kv)]]


def fly_one(v: sitl.Sitl, spec: str, config: str, out: Path, timeout_s: float = FLIGHT_TIMEOUT_S,
            sets: tuple = ()) -> dict:
    """One flight of ``spec`` against the running ``v``: its judged result (``judge_by_truth``) and how it went."""
    controller, output, mission = spec.split(":")
    run = out / spec.replace(":", "-")
    t0 = time.monotonic()
    if controller == "own":
        sitl_yardstick.fly(v.kind, v.port, mission, config, run, timeout_s)
        rc, err = 0, ""
    else:
        run.parent.mkdir(parents=True, exist_ok=True)
        with open(out / f"{run.name}.err", "w") as ef:
            p = subprocess.run(service_cmd(v.port, controller, output, mission, config, run, sets), cwd=ROOT,
                               stdout=subprocess.DEVNULL, stderr=ef, timeout=timeout_s)
        rc, err = p.returncode, (out / f"{run.name}.err").read_text()
    wall = time.monotonic() - t0
    res = {"autopilot": v.kind, "speedup": v.speedup, "spec": spec, "sets": list(sets), "rc": rc, "wall_s": round(wall, 1),
           "landed_by_us": sitl_yardstick.settle_on_ground(v.kind, v.port)}
    return judge(res, run, err, own=controller == "own")


def judge(res: dict, run: Path, err: str, own: bool) -> dict:
    """``res`` with the flight of ``run`` judged by the truth (``judge_by_truth``) and as the controller saw it."""
    try:
        j = sitl.judge_by_truth(run)
    except (OSError, AssertionError, KeyError, ValueError) as exc:
        res["error"] = f"{type(exc).__name__}: {exc}"
        res["tail"] = err[-1500:]
        return res
    s = j.pop("summary")
    res["seen_rms_m"] = seen_rms(run)
    health = sitl_verdict.loop_health(run)
    res["loop"] = {"steps_hz_vehicle": _round(health.steps_hz), "longest_pause_s": _round(health.longest_pause_s, 3),
                   "starved": health.starved}
    res.update(rms_m=j["rms_m"], max_m=round(j["max_after_settle_m"], 3), tracked_by_truth=j["tracked"],
               outcome=s.get("outcome"), estimate_rms_m=round(j["estimate_rms_m"], 3),
               estimate_fit=_fit(j["estimate_fit"]), rows_lag_s=j["rows_lag_s"],
               end_height_m=round(j["end_height_m"], 3), climb_m=round(j["climb_m"], 2),
               landed_and_disarmed=True if own else ("landed and disarmed" in err),
               handover=s.get("handover_reason") or None, loop_rate_hz=_round(s.get("loop_rate_hz")),
               stream_rate_hz=_round(s.get("stream_rate_hz")), realtime_factor=_round(s.get("realtime_factor"), 2))
    return res


def seen_rms(run: Path) -> dict:
    """The RMS of |estimate - reference| (what the flying controller saw: the vehicle's own estimate against the
    reference) over 10-30 s and 40-60 s, from controller.csv, the same way for every controller."""
    import numpy as np

    d = np.genfromtxt(run / "controller.csv", delimiter=",", names=True)
    t = d["t_s"]
    e = np.sqrt(sum((d[f"pos_{a}"] - d[f"ref_pos_{a}"]) ** 2 for a in "xyz"))
    out = {}
    for lo, hi in ((10.0, 30.0), (40.0, 60.0)):
        m = (t >= lo) & (t <= hi)
        out[f"{lo:g}-{hi:g}"] = round(float(np.sqrt(np.mean(e[m] ** 2))), 3) if m.any() else None
    return out


def _fit(fit: dict | None) -> dict | None:
    """The estimate against the truth (sitl_truth.fit_lag), rounded for the JSON line."""
    return None if fit is None else {**fit, "rms_m": round(fit["rms_m"], 3)}


def _round(x, nd: int = 0):
    return None if x is None else round(float(x), nd)


HEADER = ("| autopilot | controller | output | mission | outcome | true RMS 10-30 s | true RMS 40-60 s | true max after "
          "10 s | seen RMS 10-30 / 40-60 | wall (s) |\n|---|---|---|---|---|---|---|---|---|---|")


def row(r: dict) -> str:
    """One table row (docs/results/sitl.md): by the truth, then as the flying controller saw it (its estimate)."""
    controller, output, mission = r["spec"].split(":")
    name = {"own": f"{'ArduCopter GUIDED' if r['autopilot'] == 'arducopter' else 'PX4 OFFBOARD'} position"}.get(
        controller, controller)
    head = f"| {r['autopilot']} x{r['speedup']:g} | {name} | {'position' if controller == 'own' else output} | {mission} |"
    if "error" in r:
        return f"{head} failed: {r['error'][:80]} | | | | | |"
    f = (lambda x: "-" if x is None else f"{x:.3f}")
    rms, seen = r["rms_m"], r.get("seen_rms_m") or {}
    outcome = "landed" if controller == "own" else r["outcome"]
    return (f"{head} {outcome} | {f(rms.get('10-30'))} | {f(rms.get('40-60'))} | {r['max_m']:.3f} | "
            f"{f(seen.get('10-30'))} / {f(seen.get('40-60'))} | {r['wall_s']:.0f} |")


def rows_from_log(log: Path, out: Path) -> list[str]:
    """The rows of a finished run of this script (its JSON lines in ``log``, its run folders in ``out``), each
    flight judged again (its new JSON line printed)."""
    rows = []
    for line in log.read_text().splitlines():
        if line.startswith("{"):
            r = json.loads(line)
            if "error" not in r:  # (judged again: the judge may have changed since)
                run = out / r["spec"].replace(":", "-")
                err_file = out / f"{run.name}.err"
                r = judge(r, run, err_file.read_text() if err_file.exists() else "", r["spec"].startswith("own:"))
                print(json.dumps(r), flush=True)
            rows.append(row(r))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--autopilot", choices=tuple(CONFIGS), required=True)
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--instance", type=int, default=7, help="the first SITL instance tried (default 7)")
    ap.add_argument("--port", type=int, help="ArduCopter: the UDP port it sends to (default: a free one)")
    ap.add_argument("--out", type=Path, default=Path("runs/sitl-table"))
    ap.add_argument("--config", help="the airframe file (default: the autopilot's *_autopilot.toml)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="passed to the service (--set), e.g. service.state_rate_hz=100")
    ap.add_argument("--mocap", action="store_true", help="PX4: EKF2 on a motion-capture pose (SIH's truth with "
                    "5 mm of noise, tests/sitl_mocap.py) instead of SIH's GPS")
    ap.add_argument("flights", nargs="*", help="CONTROLLER:OUTPUT:MISSION, or own:-:MISSION (default: all ten)")
    ap.add_argument("--rows-from", type=Path, metavar="LOG", help="print the rows of an earlier run (its output "
                    "LOG, its --out folder) and fly nothing")
    a = ap.parse_args(argv)
    if a.rows_from:
        print("\n".join([HEADER, *rows_from_log(a.rows_from, a.out)]))
        return 0
    if a.mocap and a.autopilot != "px4":
        ap.error("--mocap is for PX4 SIH (ArduCopter SITL's EKF3 is already within 0.02 m of its truth)")
    found = sitl.find_arducopter() if a.autopilot == "arducopter" else sitl.find_px4()
    if found.why:
        print(found.why, file=sys.stderr)
        return 2
    config = a.config or CONFIGS[a.autopilot]
    speed = a.speedup if a.autopilot == "arducopter" else sitl.px4_speedup(a.speedup)
    v = (sitl.arducopter(found, speed, port=a.port, first_instance=a.instance) if a.autopilot == "arducopter"
         else sitl.px4(found, speed, first_instance=a.instance, mocap=a.mocap))
    results = []
    try:
        ready = sitl.start_ready(v, 120.0)
        print(f"# {a.autopilot} x{speed:g} instance {v.instance} port {v.port}: ready after {ready.ready_s:.1f} s wall",
              file=sys.stderr)
        for spec in a.flights or ALL:
            r = fly_one(v, spec, config, a.out, sets=tuple(a.sets))
            results.append(r)
            print(json.dumps(r), flush=True)
            if not v.alive():
                print(f"# the SITL died:\n{v.log_tail()}", file=sys.stderr)
                break
    finally:
        a.out.mkdir(parents=True, exist_ok=True)
        try:  # the SITL's own log, kept (its working folder goes with it)
            shutil.copy(v.log_path, a.out / f"{a.autopilot}-sitl.out")
        except (OSError, TypeError):
            pass
        v.stop()
    print("\n".join([HEADER, *(row(r) for r in results)]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
