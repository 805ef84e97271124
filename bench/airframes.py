"""The airframe table of docs/results/airframes.md: every airframe file x the built-in missions, offline, as
``python -m offboard simulate --config <file> --mission <m>`` flies them (the same ``run_simulation`` and
``summarize``), printed as Markdown.

    python bench/airframes.py              # the table of docs/results/airframes.md (12 runs)
    python bench/airframes.py --stress     # plus the stress table: 1.5x motor lag, docs/airframes.md section 6
                                           # scaling, (65) jumping at 5 s, start yaw 3 rad off
    python bench/airframes.py --tuning     # plus the tuning runs the airframe files cite (Table 1 against the
                                           # chosen values, at each file's motor lag and at 1.5x it)

Columns: "RMS 0-end" / "max 0-end" are over the whole flight, from the start on the ground to the mission's land
marker (where an offline run ends); "RMS 10-end" / "max 10-end" over what ``tracked`` judges (after
``[outcome] settle_s`` = 10 s; "max 10-end" is summary.json's ``max_position_error_m``). Errors are the norm of
p - p_d. "sat" is the share of steps with any channel saturated (and yaw alone), "viol" the envelope violations
(step, axis pairs), "tilt" the largest tilt reached (deg). Runs are deterministic: the same commit gives the same
table. ``--jobs`` runs that many at once (default 2).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from multiprocessing import Pool
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import commit  # noqa: E402  (the commit measured, as every bench says it)

FRAMES = {  # airframe name -> config file (relative to the repository)
    "paper": "configs/paper.toml",
    "x500": "configs/airframes/x500.toml",
    "sih": "configs/airframes/sih.toml",
    "ardupilot-quad": "configs/airframes/ardupilot_quad.toml",
}
MISSIONS = ("hover", "figure8", "square")
# docs/airframes.md section 6: the share of each channel's authority the paper run takes, kept per frame
SECTION6_SCALE = {"paper": [1, 1, 1, 1, 1, 1], "x500": [1.176, 1.176, 1.301, 1.592, 1.586, 0.0792],
                  "sih": [1.535, 1.535, 1.960, 1.225, 1.225, 0.1021],
                  "ardupilot-quad": [2.038, 2.038, 2.947, 3.503, 3.503, 0.1497]}
TABLE1 = ("envelope.rho_inf=[0.1,0.1,0.1,0.1,0.1,0.1]", "controller.ka3=[20,20,20]", "controller.ka4=[20,20,20]")


def _vec(v) -> str:
    return "[" + ",".join(f"{x:g}" for x in v) + "]"


def run(job: tuple[str, str, str, tuple[str, ...]]) -> dict:
    """One offline flight; the numbers of one table row."""
    import numpy as np

    from offboard.config import load_config
    from offboard.mission import load_mission
    from offboard.recorder import LOG_COLUMNS
    from offboard.runlog import summarize
    from offboard.sim import run_simulation

    label, path, mission, overrides = job
    cfg = load_config(ROOT / path, list(overrides))
    res = run_simulation(cfg, "ssnn-appc", progress=False, mission=load_mission(mission))
    s = summarize(res)
    t = res.time_s
    e = np.linalg.norm(res.position_error_m, axis=1)
    late = t >= cfg.outcome.settle_s
    col = {c: i for i, c in enumerate(LOG_COLUMNS)}
    phi, theta = res.log[:, col["euler_phi"]], res.log[:, col["euler_theta"]]
    tilt = np.degrees(np.arccos(np.clip(np.cos(phi) * np.cos(theta), -1.0, 1.0)))
    return {
        "label": label, "airframe": s["airframe"], "mission": mission, "flight_s": s["simulated_s"],
        "tracked": s["tracked"], "lost_at_s": s["lost_at_s"], "nonfinite": s["nonfinite"],
        "rms_all": float(np.sqrt(np.mean(e ** 2))), "max_all": float(e.max()),
        "rms_late": float(np.sqrt(np.mean(e[late] ** 2))) if late.any() else None,
        "max_late": s["max_position_error_m"],
        "sat": s["saturation_fraction"], "sat_psi": s["saturation_fraction_per_channel"]["psi"],
        "viol": s["envelope_violations"], "tilt_deg": float(np.nanmax(tilt)),
        "thrust_peak_N": float(np.max(res.log[:, col["thrust_N"]])),
    }


def _f(v, digits=3) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return f"{v:.{digits}f}" if v < 1000 else f"{v:.3g}"


def _tracked(r: dict) -> str:
    if r["tracked"]:
        return "yes"
    if r["lost_at_s"] is not None:
        return f"**lost at {r['lost_at_s']:.1f} s**"
    return "not judged" if r["tracked"] is None else "**NO**"


HEAD = ["", "mission", "flight (s)", "tracked", "RMS 0-end (m)", "RMS 10-end (m)", "max 0-end (m)",
        "max 10-end (m)", "sat (any / yaw)", "viol", "tilt (deg)"]


def table(rows: list[dict]) -> str:
    lines = ["| " + " | ".join(HEAD) + " |", "|" + "|".join("---" for _ in HEAD) + "|"]
    for r in rows:
        lines.append("| " + " | ".join([
            r["label"], r["mission"], f"{r['flight_s']:.1f}", _tracked(r), _f(r["rms_all"], 4),
            _f(r["rms_late"], 4), _f(r["max_all"]), _f(r["max_late"]),
            f"{100 * r['sat']:.2f} / {100 * r['sat_psi']:.2f} %", str(r["viol"]), f"{r['tilt_deg']:.0f}"]) + " |")
    return "\n".join(lines)


def _lag(name: str) -> float:
    from offboard.config import load_config

    return float(load_config(ROOT / FRAMES[name]).plant.motor_time_constant_s)


def main_jobs() -> list:
    return [(name, path, m, ()) for name, path in FRAMES.items() for m in MISSIONS]


def stress_jobs() -> list:
    jobs = []
    for name, path in FRAMES.items():
        lag = _lag(name)
        if lag > 0:
            jobs += [(f"{name}, lag 1.5x ({1.5 * lag * 1000:g} ms)", path, m,
                      (f"model.motor_time_constant_s={1.5 * lag:g}",)) for m in MISSIONS]
        if name != "paper":
            jobs += [(f"{name}, (65) scaled as docs section 6", path, m,
                      (f"disturbance.channel_scale={_vec(SECTION6_SCALE[name])}",)) for m in MISSIONS]
        jobs += [(f"{name}, (65) jumps at 5 s", path, m, ("disturbance.jump_s=5.0",)) for m in ("hover", "square")]
        jobs += [(f"{name}, start yaw 3 rad off", path, m, ("scenario.initial_euler_rad=[0,0,3.0]",))
                 for m in ("figure8", "square")]
    return jobs


def tuning_jobs() -> list:
    jobs = []
    for name in ("x500", "sih"):
        path, lag = FRAMES[name], _lag(name)
        for tau in (0.0, lag, 1.5 * lag):
            lag_set = (f"model.motor_time_constant_s={tau:g}",)
            jobs += [(f"{name}, Table 1, lag {tau * 1000:g} ms", path, m, TABLE1 + lag_set) for m in MISSIONS]
            if tau > 0:
                jobs += [(f"{name}, chosen, lag {tau * 1000:g} ms", path, m, lag_set) for m in MISSIONS]
    for tau in (0.02, 0.03):
        jobs += [(f"ardupilot-quad, Table 1, lag {tau * 1000:g} ms", FRAMES["ardupilot-quad"], m,
                  (f"model.motor_time_constant_s={tau:g}",)) for m in ("figure8",)]
    return jobs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stress", action="store_true", help="also the stress table")
    ap.add_argument("--tuning", action="store_true", help="also the tuning runs the airframe files cite")
    ap.add_argument("--jobs", type=int, default=2, help="runs at once (default %(default)s)")
    args = ap.parse_args(argv)
    sections = [("Airframes x missions", main_jobs())]
    if args.stress:
        sections.append(("Stress", stress_jobs()))
    if args.tuning:
        sections.append(("Tuning runs", tuning_jobs()))
    wall = time.perf_counter()
    print(f"commit {commit()}, `python bench/airframes.py{' --stress' if args.stress else ''}"
          f"{' --tuning' if args.tuning else ''}`\n")
    with Pool(max(1, args.jobs)) as pool:
        for title, jobs in sections:
            rows = pool.map(run, jobs)
            print(f"### {title}\n\n{table(rows)}\n", flush=True)
    print(f"({time.perf_counter() - wall:.0f} s wall)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
