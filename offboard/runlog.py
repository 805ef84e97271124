"""Run folders (docs/design.md §8): ``summary.json`` metrics and ``controller.csv`` internals of a simulation or flight.

Outcome (issue 21; issues 8 and 9 before it), judged by the true flight, never by the supervisor's thresholds.
``[outcome]`` sets the rule (configs/paper.toml says why its values): after ``settle_s``,

* ``lost_at_s``: the first step with the true position error norm >= ``lost_threshold_m`` (null if none), or
  before ``settle_s`` the first with it >= ``startup_lost_threshold_m`` (the start-up's own bound);
  ``max_position_error_m`` the largest error after the settle time;
* ``tracked`` (bool): no loss, no non-finite value, and that largest error strictly below
  ``tracked_max_error_m``;
* ``outcome``, one of :data:`OUTCOMES`: ``lost`` (lost_at_s set, or a non-finite value; a hand-over after the loss
  does not excuse it), else ``handed_over`` (the supervisor handed the vehicle to the autopilot: ``handed_over_at_s``,
  ``handover_reason``), else ``degraded`` when any of ``degraded_reasons`` holds: the Simplex safety controller flew
  part of it (``safety_s`` seconds, its ``safety_switches`` with their reasons), an envelope was re-opened
  (``recoveries``) or widened by the controller itself (``envelope_contained``, ``envelope_floored``: its
  containment and torque floor, control/envelope.py), or the error left the tolerance (not ``tracked``); else
  ``tracked``. Null when not judged (a run
  shorter than the settle time that its start-up's bound did not lose).

``ran_to_end`` (it replaces issue 8's ``completed``, which said true beside a lost run) only says the run reached
its planned end, or a hand-over, without a stop, an interruption or a non-finite state: how it flew is the
outcome's. ``envelope_violations`` counts steps against the envelope the controller flew (widened by the
supervisor's re-opens and the controller's own widenings); ``envelope_violations_unwidened`` against (18) without
any re-open (the supervisor counts them; without one, the controller does where it widens its own envelope, and
where it does not nothing widens and the two are equal).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path
from typing import Callable

import numpy as np

from .config import config_to_dict
from .control.types import ATTITUDE_AXES, AXES, CHANNEL_NAMES, POSITION_AXES
from .paths import PACKAGE_PARENT
from .metrics import SUMMARY_WINDOWS, RunningMetrics
from .recorder import LOG_COLUMNS, SimulationResult

__all__ = ["summarize", "write_run", "format_table", "git_commit", "tracking_outcome", "outcome_cell",
           "run_outcome", "supervision_summary", "degraded_reasons", "OUTCOMES", "SUMMARY_WINDOWS", "RunRecording"]

OUTCOMES = ("tracked", "degraded", "handed_over", "lost")
# writes a run folder's recording (flight.mcap) from its result and folder; returns summary.json ``mcap``
RunRecording = Callable[[SimulationResult, Path], dict]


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
                     nonfinite: bool = False, tracked_max_error_m: float | None = None,
                     startup_lost_m: float = math.inf) -> dict:
    """``tracked``, ``lost_at_s`` and ``max_position_error_m`` of a run (module docstring); a NaN error counts as
    lost. ``tracked_max_error_m`` None: the lost threshold; ``startup_lost_m``: the start-up's bound (inf: none)."""
    after = t >= settle_s
    early = ~after & ~(err_norm < startup_lost_m)
    lost_early = float(t[int(np.argmax(early))]) if early.any() else None
    if not after.any():
        return {"tracked": None if lost_early is None else False, "lost_at_s": lost_early,
                "max_position_error_m": None}
    e, ta = err_norm[after], t[after]
    bad = ~(e < lost_threshold_m)
    lost = lost_early if lost_early is not None else (float(ta[int(np.argmax(bad))]) if bad.any() else None)
    finite = e[np.isfinite(e)]
    worst = float(finite.max()) if len(finite) else None
    bound = lost_threshold_m if tracked_max_error_m is None else tracked_max_error_m
    return {"tracked": lost is None and not nonfinite and worst is not None and worst < bound, "lost_at_s": lost,
            "max_position_error_m": worst}


def degraded_reasons(tracked: bool | None, recoveries: int, safety_s: float, safety_why: list[str],
                     max_error_m: float | None = None, tolerance_m: float | None = None,
                     contained: int = 0) -> list[str]:
    """Why a run that was neither lost nor handed over is ``degraded`` (empty: it is ``tracked``). ``contained``:
    the steps whose envelope the controller itself widened (its containment and torque floor)."""
    why = []
    if safety_s > 0:
        why.append(f"safety controller flew {safety_s:.2f} s" + (f" ({', '.join(safety_why)})" if safety_why else ""))
    if recoveries > 0:
        why.append(f"envelope re-opened {recoveries} times")
    if contained > 0:
        why.append(f"envelope widened by the controller in {contained} steps")
    if tracked is False:
        what = f"max error {max_error_m:.3f} m" if max_error_m is not None else "error"
        why.append(f"{what} not below the tolerance" + (f" {tolerance_m:g} m" if tolerance_m is not None else ""))
    return why


def run_outcome(tracked: bool | None, recoveries: int, handed_over_at_s: float | None,
                lost_at_s: float | None = None, nonfinite: bool = False, safety_s: float = 0.0) -> str | None:
    """One of :data:`OUTCOMES` (module docstring), or None for a run that is not judged."""
    if lost_at_s is not None or nonfinite:
        return "lost"
    if handed_over_at_s is not None:
        return "handed_over"
    if tracked is None:
        return None
    if not tracked or recoveries > 0 or safety_s > 0:
        return "degraded"
    return "tracked"


def supervision_summary(res: SimulationResult, tracking: dict, nonfinite: bool = False) -> dict:
    """The outcome keys of summary.json (issues 9 and 21) for a recorded run; ``tracking`` is
    :func:`tracking_outcome`'s (or the metrics') dict."""
    sv, sx, oc = res.supervision, res.simplex or {}, res.cfg.outcome
    per_axis = sv.recoveries_per_axis if sv is not None else (0,) * len(AXES)
    at = sv.handed_over_at_s if sv is not None else None
    recoveries = int(sum(per_axis))
    contained = tuple(int(v) for v in (res.contained if res.contained is not None else np.zeros(len(AXES))))
    floored = tuple(int(v) for v in (res.floored if res.floored is not None else np.zeros(len(AXES))))
    widened = sum(contained) + sum(floored)
    safety_s = float(sx.get("safety_s", 0.0))
    tracked = tracking["tracked"]
    outcome = run_outcome(tracked, recoveries + widened, at, tracking["lost_at_s"], nonfinite, safety_s)
    why = (degraded_reasons(tracked, recoveries, safety_s, list(sx.get("reasons", [])),
                            tracking["max_position_error_m"], oc.tracked_max_error_m, widened)
           if outcome == "degraded" else [])
    own = res.violations_unwidened if res.violations_unwidened is not None else res.violations
    unwidened = (sv.violations_unwidened_per_axis if sv is not None and sv.violations_unwidened_per_axis is not None
                 else tuple(int(v) for v in own))
    return {"outcome": outcome, "degraded_reasons": why, "supervisor": sv is not None,
            "simplex": bool(sx), "safety_s": safety_s, "safety_switches": list(sx.get("switches", [])),
            "recoveries": recoveries, "recoveries_per_axis": dict(zip(AXES, (int(n) for n in per_axis))),
            "handed_over_at_s": at, "handover_reason": sv.handover_reason if sv is not None else "",
            "envelope_contained": sum(contained), "envelope_contained_per_axis": dict(zip(AXES, contained)),
            "envelope_floored": sum(floored), "envelope_floored_per_axis": dict(zip(AXES, floored)),
            "envelope_violations_unwidened": int(sum(unwidened)),
            "envelope_violations_unwidened_per_axis": dict(zip(AXES, (int(v) for v in unwidened)))}


def summarize(res: SimulationResult) -> dict:
    """The metrics of ``summary.json`` (issue 2 shape, plus per-axis detail and provenance), then ``res.extra``.

    The metrics come from ``res.metrics`` when the recorder streamed them (a service flight: the histories were
    folded chunk by chunk, :mod:`offboard.metrics`), else from the histories in ``res``, folded here at once.
    ``res.extra`` adds keys (the service's link statistics) or replaces computed ones in place (the service's own
    ``realtime_factor``, over flown rather than recorded time), so the key order stays that of this function."""
    dist, oc = res.cfg.disturbance, res.cfg.outcome
    mx = res.metrics
    if mx is None:
        mx = RunningMetrics(dist.jump_s, oc.lost_threshold_m, oc.settle_s, oc.tracked_max_error_m,
                            oc.startup_lost_threshold_m)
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
        "ran_to_end": res.completed,
        **supervision_summary(res, tracking, res.nonfinite),
        **tracking,
        "tracking_rule": {"lost_threshold_m": oc.lost_threshold_m, "settle_s": oc.settle_s,
                          "tracked_max_error_m": oc.tracked_max_error_m,
                          "startup_lost_threshold_m": oc.startup_lost_threshold_m},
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
        summary["outcome"] = run_outcome(summary["tracked"], summary["recoveries"] + summary["envelope_contained"]
                                         + summary["envelope_floored"], summary["handed_over_at_s"],
                                         summary["lost_at_s"], summary["nonfinite"], summary["safety_s"])
    return summary


def write_run(res: SimulationResult, out_dir: str | Path, recording: RunRecording | None = None) -> dict:
    """Write ``controller.csv``, ``summary.json`` (with ``res.extra`` and ``mcap``) and ``config.json`` into out_dir,
    and ``flight.mcap`` (the Foxglove channels) through ``recording``; returns the summary.

    ``recording(res, out_dir)`` writes the recording once controller.csv is in place and returns its message counts
    per channel (summary.json ``mcap``). The caller hands it in (the command line:
    :func:`offboard.foxglove.record.record_run_folder`), since the run folder sits below Foxglove; None writes no
    recording (``mcap`` null). A recording that fails never costs the run folder: ``mcap`` then holds its error.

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
    summary["mcap"] = _recorded(recording, res, out)
    _atomic_write(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    _atomic_write(out / "config.json", json.dumps(config_to_dict(res.cfg), indent=2) + "\n")
    return summary


def _recorded(recording: RunRecording | None, res: SimulationResult, out: Path) -> dict | None:
    """What ``recording`` wrote (summary.json ``mcap``), or the error that kept it from being written."""
    if recording is None:
        return None
    try:
        return recording(res, out)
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
    """The table's "outcome" cell: tracked, degraded (its safety seconds and re-opens), handed over at t (the
    limit), lost at t, not judged (a run shorter than the settle time), NO (lost without a time: non-finite); then
    whether the run stopped early or had a non-finite value. A summary from before issue 9 (no "outcome") is read
    from "tracked"; one from before issue 21 may say "recovered" and "completed"."""
    lost, outcome = s.get("lost_at_s"), s.get("outcome")
    if "outcome" not in s:  # before issue 9 "tracked" was the verdict: false was lost
        outcome = {True: "tracked", False: "lost"}.get(s.get("tracked"))
    if outcome == "lost" or (outcome is None and lost is not None):
        cell = f"lost at {lost:.1f} s" if lost is not None else "NO"
    elif outcome == "handed_over":
        why = (s.get("handover_reason") or "").partition(":")[0]
        cell = f"handed over at {s['handed_over_at_s']:.1f} s" + (f" ({why})" if why else "")
    elif outcome in ("degraded", "recovered"):
        parts = []
        if s.get("safety_s"):
            parts.append(f"safety {s['safety_s']:.1f} s")
        if s.get("recoveries"):
            parts.append(f"{s['recoveries']} re-opens")
        if s.get("tracked") is False:
            parts.append("off tolerance")
        cell = "degraded" + (f" ({', '.join(parts)})" if parts else "")
    elif outcome == "tracked":
        cell = "tracked"
    else:
        cell = "not judged" if s.get("tracked") is None else "NO"
    if s.get("nonfinite"):
        cell += " (non-finite)"
    elif not s.get("ran_to_end", s.get("completed", True)):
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
