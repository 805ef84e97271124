"""A MAVLink flight judged on the true flight: simbridge's ``--truth`` log against the run's reference.

Over MAVLink the service only knows the estimate the vehicle streams; with the realistic profile that estimate is
late, drifting and noisy, so the run's own RMS is the error of the estimate, not of the vehicle. simbridge's
``--truth FILE`` writes the true position on the scenario clock (which starts at offboard entry, as the service's
reference clock does); :func:`true_flight` interpolates it at the run's rows and measures it against the reference
recorded there, with the run's own rules (``[outcome]``: lost past ``lost_threshold_m`` after ``settle_s``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["true_flight"]


def _rms(t: np.ndarray, e: np.ndarray, lo: float, hi: float) -> float | None:
    m = (t >= lo) & (t < hi)
    return float(np.sqrt(np.mean(e[m] ** 2))) if np.any(m) else None


def true_flight(run_dir: str | Path, truth_csv: str | Path, lost_threshold_m: float | None = None,
                settle_s: float = 10.0, tracked_max_error_m: float | None = None) -> dict:
    """{"rms_10_30", "rms_40_60", "max_after_settle", "outcome", "estimate_rms"} of the true position error norm (m).
    ``estimate_rms``: the RMS of estimate - truth over the flight (what the vehicle's estimate adds). The rule is
    issue 21's (``offboard.runlog``): lost at ``lost_threshold_m`` (before ``settle_s`` at the rule's
    ``startup_lost_threshold_m``), tracked only below ``tracked_max_error_m``, else degraded; None: the run's own
    (summary.json ``tracking_rule``), else [outcome]'s defaults (2 m, 0.5 m; 4 m in the start-up)."""
    from . import load_run

    cols, _ = load_run(Path(run_dir))
    truth = np.loadtxt(truth_csv, delimiter=",", skiprows=1, ndmin=2)
    t = np.asarray(cols["t_s"], dtype=float)
    inside = (t >= truth[0, 0]) & (t <= truth[-1, 0])
    t = t[inside]
    true_p = np.stack([np.interp(t, truth[:, 0], truth[:, i]) for i in (1, 2, 3)], axis=1)
    ref = np.stack([np.asarray(cols[f"ref_pos_{a}"], dtype=float)[inside] for a in "xyz"], axis=1)
    e = np.linalg.norm(true_p - ref, axis=1)
    import json

    from ..config import OutcomeConfig

    summary = json.loads((Path(run_dir) / "summary.json").read_text())
    rule, default = summary.get("tracking_rule") or {}, OutcomeConfig()
    if lost_threshold_m is None:
        lost_threshold_m = float(rule.get("lost_threshold_m", default.lost_threshold_m))
    if tracked_max_error_m is None:
        tracked_max_error_m = float(rule.get("tracked_max_error_m", default.tracked_max_error_m))
    startup_m = float(rule.get("startup_lost_threshold_m", default.startup_lost_threshold_m))
    late = t >= settle_s
    worst = float(e[late].max()) if np.any(late) else None
    lost = (worst is not None and not worst < lost_threshold_m) or bool(np.any(~late & ~(e < startup_m)))
    est_err = np.linalg.norm(truth[:, 4:7] - truth[:, 1:4], axis=1)
    run_outcome = summary.get("outcome") or ""
    # the run's own verdict stands where it ended the flight early (a hand-over) or where the Simplex flew part of
    # it (degraded); the truth decides the rest
    if lost:
        outcome = "lost"
    elif run_outcome in ("handed_over", "lost"):
        outcome = run_outcome
    elif worst is None or worst < tracked_max_error_m and not summary.get("safety_s") and not summary.get(
            "recoveries"):
        outcome = "tracked"
    else:
        outcome = "degraded"
    return {"rms_10_30": _rms(t, e, 10.0, 30.0), "rms_40_60": _rms(t, e, 40.0, 60.0), "max_after_settle": worst,
            "outcome": outcome, "estimate_rms": float(np.sqrt(np.mean(est_err ** 2)))}
