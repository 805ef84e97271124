"""The stress matrix of issue 9 (not a test): every stress x controller, supervisor off and on, as Markdown.

Each cell is one offline run (``run_simulation``) of the paper frame (configs/paper.toml, or ``--frame``'s file) with the stress's
``--set`` overrides, then ``supervisor.enabled`` and ``simplex.enabled`` both false ("off") or both true ("on":
the supervisor and, for the APPC controllers, issue 21's Simplex switch): its outcome (summary.json ``outcome``) and,
when it flew the whole run, the RMS position error over 10-30 s / 40-60 s. Every run is also checked for what the
supervisor promises: every logged setpoint finite and within the [model] limits (4).

Usage: python bench/stress.py [--frame paper|x500|sih|ardupilot-quad] [--stress NAME ...] [--controllers NAME ...]
       [--supervisor off|on|both] [--duration S] [--json FILE] [--set KEY=VALUE ...] [--compact]
       python bench/stress.py --from-json FILE [--compact]     (the matrix of a finished run, flying nothing)
Runs one at a time (about 10 min for the whole matrix on the 2-core bench machine).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.config import load_config  # noqa: E402
from offboard.control.registry import CONTROLLERS  # noqa: E402
from offboard.mission import load_mission  # noqa: E402
from offboard.recorder import LOG_COLUMNS  # noqa: E402
from offboard.runlog import summarize  # noqa: E402
from offboard.sim import run_simulation  # noqa: E402

CIRCLE = str(ROOT / "configs" / "missions" / "fast-circle.toml")
CIRCLE_LIMITS = ("limits.max_speed_m_s=8", "limits.max_accel_m_s2=8", "limits.max_tilt_rad=0.7")

FRAMES = {"paper": "configs/paper.toml", "x500": "configs/airframes/x500.toml",
          "sih": "configs/airframes/sih.toml", "ardupilot-quad": "configs/airframes/ardupilot_quad.toml"}


def _v(xs) -> str:
    return "[" + ",".join(repr(float(x)) for x in xs) + "]"


# name -> (what it is, the --set overrides as a function of the frame's own config, mission file or None). The
# first five are issue 9's table, written relative to the frame so that the same kind of stress applies to every
# airframe file (on the paper frame they are the values exactly: 45 N, 2.5 kg, 25 N / 50 N m, ...); the
# last two are ours (docs/results/stress.md "Graceful degradation" says why). The circle is the paper frame's only (its mission
# is placed in the paper's absolute coordinates); the airframes fly their own default mission (figure8).
STRESSES: dict[str, tuple[str, object, str | None]] = {
    "nominal": ("nominal (the frame's limits; paper 30 N, 80/80/160 N m)", lambda c: (), None),
    "disturbance-x2": ("disturbance x2, thrust x1.5 (paper 45 N)", lambda c: (
        f"disturbance.scale={c.disturbance.scale * 2!r}", f"model.thrust_max_N={c.model.thrust_max_N * 1.5!r}"), None),
    "heavy": ("plant mass +25 % (paper 2.5 kg at 30 N)", lambda c: (f"plant.mass_kg={c.model.mass_kg * 1.25!r}",), None),
    "weak": ("thrust x5/6, torques x5/8, 5/8, 5/16 (paper 25 N / 50 N m)", lambda c: (
        f"model.thrust_max_N={c.model.thrust_max_N * 5 / 6!r}",
        "model.torque_max_N_m=" + _v(t * k for t, k in zip(c.model.torque_max_N_m, (5 / 8, 5 / 8, 5 / 16)))), None),
    "circle": ("circle r = 8 m at 0.9 rad/s, (65)", lambda c: CIRCLE_LIMITS, CIRCLE),
    # issue 21's three more: a 15 N wind step for 5 s after the jump, thrust at 50 % for 0.5 s, the sensor noise
    "wind-step": ("wind step 15 N (paper frame; x m g / 2 kg elsewhere) for 5 s at 35 s", lambda c: (
        f"disturbance.step_force_N=[{15.0 * c.model.mass_kg / 2.0!r},0.0,0.0]", "disturbance.step_start_s=35",
        "disturbance.step_duration_s=5"), None),
    "thrust-dip": ("thrust at 50 % for 0.5 s at 35 s", lambda c: (
        "disturbance.thrust_dip_fraction=0.5", "disturbance.thrust_dip_start_s=35",
        "disturbance.thrust_dip_duration_s=0.5"), None),
    "noise": ("sensor noise (the realistic estimate profile)", lambda c: ("noise.profile=realistic",), None),
    "gusts": ("OURS: gusts of 6 m/s^2 and 3 rad/s^2", lambda c: (
        "disturbance.kind=gust", "disturbance.gust_peak_m_s2=6", "disturbance.gust_peak_rad_s2=3"), None),
    "inertia-x2": ("OURS: plant inertia x2, torques /2 (paper 40/40/80 N m)", lambda c: (
        "plant.inertia_kg_m2=" + _v(2 * j for j in c.model.inertia_kg_m2),
        "model.torque_max_N_m=" + _v(t / 2 for t in c.model.torque_max_N_m)), None),
}
FRAME_STRESSES = [name for name in STRESSES if name != "circle"]


_THRUST, _TORQUE = LOG_COLUMNS.index("thrust_N"), [LOG_COLUMNS.index(f"torque_{a}") for a in ("phi", "theta", "psi")]


def setpoints_sane(res) -> bool:
    """Every logged setpoint finite and within the controller's limits (4)."""
    m, log = res.cfg.model, res.log
    f, tq = log[:, _THRUST], log[:, _TORQUE]
    return bool(np.all(np.isfinite(f)) and np.all(np.isfinite(tq)) and np.all((f >= 0) & (f <= m.thrust_max_N))
                and np.all(np.abs(tq) <= np.asarray(m.torque_max_N_m)))


def run_cell(stress: str, controller: str, supervised: bool, duration_s: float | None, frame: str = "paper",
             simplex: bool | None = None, extra: tuple[str, ...] = ()) -> dict:
    """One run of the matrix: its summary (a few keys) and the setpoint check. On the noiseless 1 kHz truth
    (``noise.profile=none``), as the matrix was made: the airframe files' realistic estimate is its own study
    (docs/results/estimate.md). ``simplex`` (None: as ``supervised``) turns the Simplex
    switch on or off on its own; ``extra``: more ``--set`` overrides, applied last."""
    _, sets, mission = STRESSES[stress]
    base = ROOT / FRAMES[frame]
    overrides = (["noise.profile=none"] + list(sets(load_config(base, ["noise.profile=none"])))
                 + [f"supervisor.enabled={'true' if supervised else 'false'}",
                    f"simplex.enabled={'true' if (supervised if simplex is None else simplex) else 'false'}"]
                 + list(extra))
    cfg = load_config(base, overrides)
    res = run_simulation(cfg, controller, duration_s, progress=False,
                         mission=load_mission(mission) if mission else None)
    s = summarize(res)
    keep = ("outcome", "degraded_reasons", "tracked", "lost_at_s", "recoveries", "recoveries_per_axis",
            "handed_over_at_s", "handover_reason", "safety_s", "safety_switches", "rms_position_m",
            "max_position_error_m", "envelope_violations", "envelope_violations_unwidened", "envelope_contained",
            "envelope_floored", "nonfinite",
            "ran_to_end", "simulated_s", "wall_s")
    return {"frame": frame, "stress": stress, "controller": controller, "supervisor": supervised,
            "simplex_on": bool(cfg.simplex.enabled), "setpoints_sane":
            setpoints_sane(res), **{k: s[k] for k in keep}}


def cell_text(r: dict) -> str:
    """The Markdown cell of one run: outcome, then RMS 10-30 / 40-60 (m) when the run flew them."""
    o = r["outcome"]
    if o == "handed_over":
        text = f"handed over {r['handed_over_at_s']:.1f} s ({r['handover_reason'].partition(':')[0]})"
    elif o == "lost":
        text = f"**lost** {r['lost_at_s']:.1f} s" if r["lost_at_s"] is not None else "**lost**"
    elif o == "degraded":
        parts = ([f"safety {r['safety_s']:.1f} s"] if r.get("safety_s") else []) + (
            [f"{r['recoveries']} re-opens"] if r["recoveries"] else []) + (
            [f"widened {_widened(r)} steps"] if _widened(r) else []) + ([] if r["tracked"] else ["off tolerance"])
        text = "degraded" + (f" ({', '.join(parts)})" if parts else "")
        if r["max_position_error_m"] is not None:
            text += f", max {r['max_position_error_m']:.2f} m"
    else:
        text = str(o)
    sw = r.get("safety_switches") or []
    if sw:
        text += f"; {len(sw)} switch{'es' if len(sw) > 1 else ''} from {sw[0]['at_s']:.1f} s ({sw[0]['reasons'][0]})"
    rms = r["rms_position_m"]
    if o != "lost" and rms.get("40-60") is not None:
        text += f", {rms['10-30']:.3f} / {rms['40-60']:.3f}"
    if not r["setpoints_sane"] or r["nonfinite"]:
        text += " NON-FINITE/OVER LIMIT"
    return text


def _widened(r: dict) -> int:
    """The steps whose envelope the controller itself widened (its containment and torque floor; 0 in a json of
    before them)."""
    return int(r.get("envelope_contained") or 0) + int(r.get("envelope_floored") or 0)


def compact_text(r: dict) -> str:
    """A short cell: T (tracked) with RMS 10-30 / 40-60, D (degraded) with the max error after 10 s, H (handed
    over) or L (lost) with the time; ``+`` when the Simplex switched, ``~`` when the controller widened its own
    envelope (control/envelope.py "Containment"), ``!`` when a setpoint was non-finite or over the limits."""
    o, rms = r["outcome"], r["rms_position_m"]
    if o == "tracked":
        text = "T " + " / ".join("-" if rms.get(w) is None else f"{rms[w]:.3f}" for w in ("10-30", "40-60"))
    elif o == "degraded":
        text = f"D {r['max_position_error_m']:.2f} m"
    elif o == "handed_over":
        text = f"H {r['handed_over_at_s']:.1f}"
    elif o == "lost":
        text = "L" + (f" {r['lost_at_s']:.1f}" if r["lost_at_s"] is not None else "")
    else:
        text = str(o)
    return text + ("+" if r.get("safety_switches") else "") + ("~" if _widened(r) else "") + (
        "!" if not r["setpoints_sane"] or r["nonfinite"] else "")


def matrix_markdown(rows: list[dict], stresses, controllers, cell=cell_text) -> str:
    sups = sorted({r["supervisor"] for r in rows})
    head = ["stress"] + [f"{c} {'on' if sup else 'off'}" for c in controllers for sup in sups]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    by = {(r["stress"], r["controller"], r["supervisor"]): r for r in rows}
    for st in stresses:
        cells = [STRESSES[st][0]] + [cell(by[st, c, sup]) if (st, c, sup) in by else "-"
                                     for c in controllers for sup in sups]
        lines.append("| " + " | ".join(cells) + " |")
    if cell is compact_text:  # the outcome counts per column
        counts = []
        for c in controllers:
            for sup in sups:
                got = [by[st, c, sup]["outcome"] for st in stresses if (st, c, sup) in by]
                counts.append(" / ".join(str(got.count(o)) for o in ("tracked", "degraded", "handed_over", "lost")))
        lines.append("| T / D / H / L | " + " | ".join(counts) + " |")
    return "\n".join(lines)


def _commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, timeout=5).stdout.strip() or "?"
    except (OSError, subprocess.SubprocessError):
        return "?"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frame", choices=list(FRAMES), default="paper",
                    help="the airframe file the stresses apply to (default paper; the airframes skip the circle)")
    ap.add_argument("--stress", nargs="+", choices=list(STRESSES), help="default: all (the airframes: all but circle)")
    ap.add_argument("--controllers", nargs="+", choices=CONTROLLERS, default=list(CONTROLLERS))
    ap.add_argument("--supervisor", choices=("off", "on", "both"), default="both")
    ap.add_argument("--duration", type=float, metavar="S", help="simulated seconds (default: the mission's, 60)")
    ap.add_argument("--json", default=str(ROOT / "runs" / "stress.json"), help="where to write every run's figures")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                    help="one more config override for every cell, applied last (repeatable)")
    ap.add_argument("--compact", action="store_true",
                    help="short cells (T / D / H / L, compact_text) and the outcome counts per column")
    ap.add_argument("--from-json", metavar="FILE", help="print the matrix of an earlier run's --json; fly nothing")
    args = ap.parse_args(argv)
    cell = compact_text if args.compact else cell_text
    if args.from_json:
        done = json.loads(Path(args.from_json).read_text())
        rows = done["runs"]
        order = list(dict.fromkeys(r["stress"] for r in rows))
        print(matrix_markdown(rows, order, list(dict.fromkeys(r["controller"] for r in rows)), cell))
        print(f"\n{rows[0]['frame']}, commit {done['commit']}, 1-min load {done['load_avg_1m'][0]:.2f} at the start, "
              f"{done['load_avg_1m'][1]:.2f} at the end; {len(rows)} runs in {done['wall_s']:.0f} s")
        return 0
    args.stress = args.stress or (list(STRESSES) if args.frame == "paper" else FRAME_STRESSES)
    sups = {"off": (False,), "on": (True,), "both": (False, True)}[args.supervisor]
    load0, t0, rows = os.getloadavg(), time.perf_counter(), []
    for st in args.stress:
        for c in args.controllers:
            for sup in sups:
                rows.append(run_cell(st, c, sup, args.duration, args.frame, extra=tuple(args.sets)))
                print(f"{args.frame} {st:16s} {c:10s} supervisor {'on ' if sup else 'off'}: {cell_text(rows[-1])}",
                      file=sys.stderr, flush=True)
    wall, load1 = time.perf_counter() - t0, os.getloadavg()
    print(matrix_markdown(rows, args.stress, args.controllers, cell))
    print(f"\n{args.frame} ({FRAMES[args.frame]}), commit {_commit()}, {platform.processor() or platform.machine()} ({os.cpu_count()} cores), "
          f"1-min load {load0[0]:.2f} at the start, {load1[0]:.2f} at the end; {len(rows)} runs in {wall:.0f} s")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"commit": _commit(), "load_avg_1m": [load0[0], load1[0]], "wall_s": wall,
                                           "runs": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
