"""Run folders (DESIGN 8): ``summary.json`` metrics and ``controller.csv`` internals of a simulation or flight."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np

from .config import config_to_dict
from .control.types import ATTITUDE_AXES, AXES, CHANNEL_NAMES, POSITION_AXES
from .paths import PACKAGE_PARENT
from .recorder import LOG_COLUMNS, SimulationResult

__all__ = ["summarize", "write_run", "format_table", "git_commit", "SUMMARY_WINDOWS"]

# metric windows (s), as in the issue: tracking before the jump, after it has settled, attitude overall
SUMMARY_WINDOWS = {"position": ((10.0, 30.0), (40.0, 60.0)), "attitude": ((10.0, 60.0),)}


def _rms_window(t: np.ndarray, err_norm: np.ndarray, lo: float, hi: float):
    mask = (t >= lo) & (t < hi)
    if not mask.any():
        return None
    return float(np.sqrt(np.mean(err_norm[mask] ** 2)))


def git_commit(repo: Path | None = None) -> str | None:
    """The commit the code ran from, with '+dirty' if the tree had changes; None outside git."""
    repo = repo or PACKAGE_PARENT
    try:
        rev = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=repo, capture_output=True,
                             text=True, timeout=5)
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=repo,
                               capture_output=True, text=True, timeout=5)
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def summarize(res: SimulationResult) -> dict:
    """The metrics of ``summary.json`` (issue 2 shape, plus per-axis detail and provenance), then ``res.extra``.

    ``res.extra`` adds keys (the service's link statistics) or replaces computed ones in place (the service's own
    ``realtime_factor``, over flown rather than recorded time), so the key order stays that of this function."""
    t = res.time_s
    ep = np.linalg.norm(res.position_error_m, axis=1) if len(t) else np.zeros(0)
    ea = np.linalg.norm(res.attitude_error_rad, axis=1) if len(t) else np.zeros(0)
    after = t >= res.cfg.scenario.disturbance_jump_s
    rms_pos = {f"{lo:g}-{hi:g}": _rms_window(t, ep, lo, hi) for lo, hi in SUMMARY_WINDOWS["position"]}
    rms_att = {f"{lo:g}-{hi:g}": _rms_window(t, ea, lo, hi) for lo, hi in SUMMARY_WINDOWS["attitude"]}
    per_axis = {}
    for name, err, windows in (("position", res.position_error_m, SUMMARY_WINDOWS["position"]),
                               ("attitude", res.attitude_error_rad, SUMMARY_WINDOWS["attitude"])):
        labels = POSITION_AXES if name == "position" else ATTITUDE_AXES
        per_axis[name] = {f"{lo:g}-{hi:g}": {lab: _rms_window(t, np.abs(err[:, i]), lo, hi)
                                             for i, lab in enumerate(labels)} for lo, hi in windows}
    sat = res.saturated
    neurons = {}
    for i, key in enumerate(("position", "attitude")):
        col = res.neurons[:, i] if len(t) else np.zeros(1, dtype=np.int64)
        neurons[key] = {"initial": int(col[0]), "min": int(col.min()), "max": int(col.max()),
                        "final": int(col[-1]), "splits": res.splits[i], "prunes": res.prunes[i],
                        "changed": bool(col.min() != col.max())}
    st = res.step_time_ns / 1e3
    m = res.cfg.model
    sim_s = len(t) * res.dt_s
    summary = {
        "controller": res.controller,
        "duration_s": res.duration_s,
        "simulated_s": sim_s,
        "dt_s": res.dt_s,
        "completed": res.completed,
        "nonfinite": res.nonfinite,
        "nonfinite_events": res.nonfinite_events,
        "stop_reason": res.stop_reason,
        "rms_position_m": rms_pos,
        "max_abs_position_error_m": {"after_30": float(ep[after].max()) if after.any() else None,
                                     "overall": float(ep.max()) if len(ep) else None},
        "rms_attitude_rad": rms_att,
        "final_error": {"position_m": res.position_error_m[-1].tolist() if len(t) else None,
                        "attitude_rad": res.attitude_error_rad[-1].tolist() if len(t) else None,
                        "time_s": float(t[-1]) if len(t) else None},
        "rms_per_axis": per_axis,
        "envelope_violations": int(res.violations.sum()),
        "envelope_violations_per_axis": dict(zip(AXES,
                                                 (int(v) for v in res.violations))),
        "saturation_fraction": float(sat.any(axis=1).mean()) if len(t) else 0.0,
        "saturation_fraction_per_channel": dict(zip(CHANNEL_NAMES,
                                                    (float(v) for v in sat.mean(axis=0)) if len(t) else [0.0] * 4)),
        "neurons": neurons,
        "step_time_us": {"median": float(np.median(st)) if len(st) else None,
                         "p99": float(np.percentile(st, 99)) if len(st) else None,
                         "max": float(st.max()) if len(st) else None,
                         "note": "in-loop timing of controller.update incl. Python call overhead; "
                                 "bench/bench_step.py is the reference"},
        "limits": {"thrust_N": m.thrust_max_N, "torque_N_m": [float(v) for v in m.torque_max_N_m]},
        "wall_s": res.wall_s,
        "realtime_factor": (sim_s / res.wall_s) if res.wall_s > 0 else None,
        "commit": git_commit(),
        "config": res.cfg.source,
    }
    summary.update(res.extra)
    return summary


def write_run(res: SimulationResult, out_dir: str | Path) -> dict:
    """Write ``summary.json`` (with ``res.extra``), ``controller.csv`` and ``config.json`` into out_dir; returns the
    summary.

    Each file is written once, summary.json never with NaN or infinity (``allow_nan=False``). Files are written to a
    temporary name and renamed, so an interrupted write never leaves a half file.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(res)
    _atomic_write(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    tmp = out / "controller.csv.tmp"
    np.savetxt(tmp, res.log, delimiter=",", header=",".join(LOG_COLUMNS), comments="", fmt="%.9g")
    os.replace(tmp, out / "controller.csv")
    _atomic_write(out / "config.json", json.dumps(config_to_dict(res.cfg), indent=2) + "\n")
    return summary


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _fmt(v, digits=4):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def format_table(summaries: list[dict], markdown: bool = False) -> str:
    """A short comparison table of one or more summaries."""
    head = ["controller", "done", "RMS pos 10-30 (m)", "RMS pos 40-60 (m)", "max pos >30 (m)",
            "RMS att 10-60 (rad)", "violations", "saturation", "neurons pos", "neurons att", "step us (med/p99)"]
    rows = []
    for s in summaries:
        n = s["neurons"]
        rows.append([
            s["controller"], "yes" if s["completed"] and not s["nonfinite"] else "NO",
            _fmt(s["rms_position_m"].get("10-30")), _fmt(s["rms_position_m"].get("40-60")),
            _fmt(s["max_abs_position_error_m"].get("after_30")), _fmt(s["rms_attitude_rad"].get("10-60"), 5),
            str(s["envelope_violations"]), f"{100 * s['saturation_fraction']:.2f}%",
            f"{n['position']['initial']}->{n['position']['final']} ({n['position']['min']}-{n['position']['max']})",
            f"{n['attitude']['initial']}->{n['attitude']['final']} ({n['attitude']['min']}-{n['attitude']['max']})",
            f"{_fmt(s['step_time_us']['median'], 1)}/{_fmt(s['step_time_us']['p99'], 1)}",
        ])
    if markdown:
        lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths))]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths)) for r in rows]
    return "\n".join(lines)
