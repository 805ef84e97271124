"""Run folders (DESIGN 8): ``summary.json`` metrics and ``controller.csv`` internals of a simulation or flight.

Outcome (issue 8): ``completed`` only says the run ended without a non-finite value. ``tracked`` says the position
error norm stayed below ``[outcome] lost_threshold_m`` at every step after ``[outcome] settle_s``; ``lost_at_s`` is
the first step after the settle time where it did not (null if none), ``max_position_error_m`` the largest error
after the settle time. A run that ends before the settle time is not judged (``tracked`` null); one with a
non-finite value is not tracked.

Outcome (issue 9): ``outcome`` is ``handed_over`` when the supervisor handed the vehicle to the autopilot (then
``handed_over_at_s`` and ``handover_reason`` say when and why), else ``lost`` when not tracked, ``recovered`` when
tracked with envelope recoveries (``recoveries``, ``recoveries_per_axis``), ``tracked`` when tracked without any,
null when not judged. ``supervisor`` says whether one ran. The tables print the outcome where they printed
"tracked".
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import numpy as np

from .config import config_to_dict
from .control.types import ATTITUDE_AXES, AXES, CHANNEL_NAMES, POSITION_AXES
from .paths import PACKAGE_PARENT
from .metrics import SUMMARY_WINDOWS, RunningMetrics
from .recorder import LOG_COLUMNS, SimulationResult

__all__ = ["summarize", "write_run", "format_table", "git_commit", "tracking_outcome", "outcome_cell",
           "run_outcome", "supervision_summary", "OUTCOMES", "SUMMARY_WINDOWS"]

OUTCOMES = ("tracked", "recovered", "handed_over", "lost")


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


def tracking_outcome(t: np.ndarray, err_norm: np.ndarray, lost_threshold_m: float, settle_s: float,
                     nonfinite: bool = False) -> dict:
    """``tracked``, ``lost_at_s`` and ``max_position_error_m`` of a run (module docstring); a NaN error counts as
    lost."""
    after = t >= settle_s
    if not after.any():
        return {"tracked": None, "lost_at_s": None, "max_position_error_m": None}
    e, ta = err_norm[after], t[after]
    bad = ~(e < lost_threshold_m)
    lost = float(ta[int(np.argmax(bad))]) if bad.any() else None
    finite = e[np.isfinite(e)]
    return {"tracked": lost is None and not nonfinite, "lost_at_s": lost,
            "max_position_error_m": float(finite.max()) if len(finite) else None}


def run_outcome(tracked: bool | None, recoveries: int, handed_over_at_s: float | None) -> str | None:
    """One of :data:`OUTCOMES` (module docstring), or None for a run that is not judged."""
    if handed_over_at_s is not None:
        return "handed_over"
    if tracked is None:
        return None
    if not tracked:
        return "lost"
    return "recovered" if recoveries > 0 else "tracked"


def supervision_summary(res: SimulationResult, tracked: bool | None) -> dict:
    """The outcome keys of summary.json (issue 9) for a recorded run."""
    sv = res.supervision
    per_axis = sv.recoveries_per_axis if sv is not None else (0,) * len(AXES)
    at = sv.handed_over_at_s if sv is not None else None
    return {"outcome": run_outcome(tracked, sum(per_axis), at), "supervisor": sv is not None,
            "recoveries": int(sum(per_axis)), "recoveries_per_axis": dict(zip(AXES, (int(n) for n in per_axis))),
            "handed_over_at_s": at, "handover_reason": sv.handover_reason if sv is not None else ""}


def summarize(res: SimulationResult) -> dict:
    """The metrics of ``summary.json`` (issue 2 shape, plus per-axis detail and provenance), then ``res.extra``.

    The metrics come from ``res.metrics`` when the recorder streamed them (a service flight: the histories were
    folded chunk by chunk, :mod:`offboard.metrics`), else from the histories in ``res``, folded here at once.
    ``res.extra`` adds keys (the service's link statistics) or replaces computed ones in place (the service's own
    ``realtime_factor``, over flown rather than recorded time), so the key order stays that of this function."""
    dist, oc = res.cfg.disturbance, res.cfg.outcome
    mx = res.metrics
    if mx is None:
        mx = RunningMetrics(dist.jump_s, oc.lost_threshold_m, oc.settle_s)
        mx.fold(res.time_s, res.position_error_m, res.attitude_error_rad, res.saturated, res.neurons,
                res.step_time_ns)
    rms_pos = {w.label: w.rms() for w in mx.position}
    rms_att = {w.label: w.rms() for w in mx.attitude}
    per_axis = {name: {w.label: dict(zip(labels, w.rms_axes())) for w in windows}
                for name, windows, labels in (("position", mx.position, POSITION_AXES),
                                              ("attitude", mx.attitude, ATTITUDE_AXES))}
    n = mx.n
    m = res.cfg.model
    final = mx.final
    sim_s = n * res.dt_s  # one step a plant step; with a slower state stream ([noise] state_rate_hz) the flown time:
    last_t = final[0] if final else None
    if last_t is not None and last_t + res.dt_s > sim_s + 1e-9:
        sim_s = last_t + res.dt_s
    tracking = mx.outcome(res.nonfinite)
    summary = {
        "controller": res.controller,
        "mission": res.mission,
        "airframe": res.cfg.airframe.name,
        "duration_s": res.duration_s,
        "simulated_s": sim_s,
        "dt_s": res.dt_s,
        "completed": res.completed,
        **supervision_summary(res, tracking["tracked"]),
        **tracking,
        "tracking_rule": {"lost_threshold_m": oc.lost_threshold_m, "settle_s": oc.settle_s},
        "nonfinite": res.nonfinite,
        "nonfinite_events": res.nonfinite_events,
        "stop_reason": res.stop_reason,
        "rms_position_m": rms_pos,
        "max_abs_position_error_m": {"after_30": mx.max_after_jump, "overall": mx.max_overall},
        "rms_attitude_rad": rms_att,
        "final_error": {"position_m": final[1] if final else None, "attitude_rad": final[2] if final else None,
                        "time_s": final[0] if final else None},
        "rms_per_axis": per_axis,
        "envelope_violations": int(res.violations.sum()),
        "envelope_violations_per_axis": dict(zip(AXES,
                                                 (int(v) for v in res.violations))),
        "saturation_fraction": mx.sat_any / n if n else 0.0,
        "saturation_fraction_per_channel": dict(zip(CHANNEL_NAMES,
                                                    (float(v) / n for v in mx.sat_channels) if n else [0.0] * 4)),
        "neurons": mx.neurons(res.splits, res.prunes),
        "step_time_us": {**mx.step_time_us(),
                         "note": "in-loop timing of controller.update incl. Python call overhead; "
                                 "bench/bench_step.py is the reference"},
        "limits": {"thrust_N": m.thrust_max_N, "torque_N_m": [float(v) for v in m.torque_max_N_m]},
        "disturbance": {"kind": dist.kind, "scale": dist.scale,
                        "channel_scale": [float(v) for v in dist.channel_scale]},
        "disturbance_jump_s": dist.jump_s if dist.kind == "paper" else None,  # the report's t = 30 s line
        "wall_s": res.wall_s,
        "realtime_factor": (sim_s / res.wall_s) if res.wall_s > 0 else None,
        "commit": git_commit(),
        "config": res.cfg.source,
        "overrides": list(res.cfg.overrides),
    }
    summary.update(res.extra)
    if "tracked" in res.extra:  # the service judged the flight itself (a lost vehicle): the outcome follows it
        summary["outcome"] = run_outcome(summary["tracked"], summary["recoveries"], summary["handed_over_at_s"])
    return summary


def write_run(res: SimulationResult, out_dir: str | Path) -> dict:
    """Write ``controller.csv``, ``flight.mcap`` (the Foxglove channels, issue 12), ``summary.json`` (with
    ``res.extra`` and ``mcap``: the recording's message counts per channel) and ``config.json`` into out_dir; returns
    the summary.

    Each file is written once, summary.json never with NaN or infinity (``allow_nan=False``). Files are written to a
    temporary name and renamed, so an interrupted write never leaves a half file.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(res)
    if res.log_path is not None:  # the recorder streamed the rows to this file: move it into place
        os.replace(res.log_path, out / "controller.csv")
    else:
        tmp = out / "controller.csv.tmp"
        np.savetxt(tmp, res.log, delimiter=",", header=",".join(LOG_COLUMNS), comments="", fmt="%.9g")
        os.replace(tmp, out / "controller.csv")
    summary["mcap"] = _flight_mcap(res, out)
    _atomic_write(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    _atomic_write(out / "config.json", json.dumps(config_to_dict(res.cfg), indent=2) + "\n")
    return summary


def _flight_mcap(res: SimulationResult, out: Path) -> dict:
    """flight.mcap of the run (issue 12; :mod:`offboard.foxglove.record`): the Foxglove bridge's channels from
    controller.csv's rows; its message counts per channel, or the error that kept it from being written."""
    from .foxglove.record import MCAP_NAME, csv_rows, write_mcap

    flown = "output" in res.extra  # a service flight (its summary says which output it flew)
    kw = {"vehicle": res.extra.get("vehicle", "vehicle1"), "thrust_max_N": res.cfg.model.thrust_max_N,
          "mode": "OFFBOARD" if flown else "OFFLINE", "output": res.extra.get("output", "torque")}
    try:
        if res.log_path is not None or flown:
            columns, rows = csv_rows(out / "controller.csv")
            return write_mcap(out / MCAP_NAME, rows, columns, **kw)
        return write_mcap(out / MCAP_NAME, res.log, LOG_COLUMNS, **kw)
    except Exception as exc:  # the recording is a view of the run: it never costs the run folder
        return {"file": None, "error": " ".join(f"{type(exc).__name__}: {exc}".split())}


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


def outcome_cell(s: dict) -> str:
    """The table's "outcome" cell: tracked, recovered (n recoveries), handed over at t (the limit), lost at t,
    not judged (a run shorter than the settle time), NO (lost without a time: non-finite); then whether the run
    stopped early or had a non-finite value. A summary from before issue 9 (no "outcome") is read from "tracked"."""
    lost, outcome = s.get("lost_at_s"), s.get("outcome")
    if "outcome" not in s:
        outcome = run_outcome(s.get("tracked"), 0, None)
    if outcome == "handed_over":
        why = (s.get("handover_reason") or "").partition(":")[0]
        cell = f"handed over at {s['handed_over_at_s']:.1f} s" + (f" ({why})" if why else "")
    elif outcome == "recovered":
        cell = f"recovered ({s.get('recoveries', 0)})"
    elif outcome == "tracked":
        cell = "tracked"
    elif lost is not None:
        cell = f"lost at {lost:.1f} s"
    else:
        cell = "not judged" if s.get("tracked") is None else "NO"
    if s.get("nonfinite"):
        cell += " (non-finite)"
    elif not s.get("completed", True):
        cell += " (stopped)"
    return cell


def format_table(summaries: list[dict], markdown: bool = False) -> str:
    """A short comparison table of one or more summaries."""
    head = ["controller", "outcome", "RMS pos 10-30 (m)", "RMS pos 40-60 (m)", "max pos >30 (m)",
            "RMS att 10-60 (rad)", "violations", "saturation", "neurons pos", "neurons att", "step us (med/p99)"]
    rows = []
    for s in summaries:
        n = s["neurons"]
        rows.append([
            s["controller"], outcome_cell(s),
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
