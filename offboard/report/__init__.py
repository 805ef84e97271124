"""Figures of a run folder, named after Liu et al. 2023, Section IV (Figs. 5-14).

A run folder holds ``controller.csv`` (header row = ``offboard.sim.LOG_COLUMNS``, 100 Hz rows) and, optionally,
``summary.json`` (``controller``, ``duration_s``, ``dt_s``, ``limits`` = {"thrust_N": f, "torque_N_m": [3]}, ...).

    python -m offboard report DIR [--out OUT] [--compare DIR2 ...]

Figures written (into ``DIR/figures`` by default):

* ``fig05_trajectory_3d.png``   3-D path, actual vs reference.
* ``fig06_errors_in_envelope.png``  (a) attitude, (b) position errors inside the envelope -rho..+rho.
* ``fig07_tracking.png``        x, y, z vs reference; phi, theta, psi vs the filtered desired attitude.
* ``fig08_control_inputs.png``  thrust and torques (applied and demanded, with saturation limits) and the
  lumped disturbance estimate d_hat vs the true d.
* ``fig09_filter_errors.png``   command filter errors xi.
* ``fig10_eta_hat.png``         adaptive filter bounds eta_hat.
* ``fig11_neurons.png``         SSNN neuron counts.
* ``fig12_weight_norms.png``    ||W_p||, ||W_a||.
* ``envelope_delta_u.png``      saturation auxiliary delta_u and envelope rho, with saturated spans shaded.
* ``simplex_switch.png``        only when summary.json lists Simplex switches: error, tilt, thrust, px4-pos's spans.
* ``fig13_compare_errors.png``, ``fig14_compare_inputs.png`` only with ``--compare``.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from . import figures as F
from .run import ReportError, Run, load_run

_Run = Run  # the name tests and older scripts use

__all__ = ["ReportError", "load_run", "Run", "make_report", "report_command", "build_parser", "main", "FIGURES",
           "COMPARE_FIGURES"]

FIGURES = (
    "fig05_trajectory_3d.png",
    "fig06_errors_in_envelope.png",
    "fig07_tracking.png",
    "fig08_control_inputs.png",
    "fig09_filter_errors.png",
    "fig10_eta_hat.png",
    "fig11_neurons.png",
    "fig12_weight_norms.png",
    "envelope_delta_u.png",
)
COMPARE_FIGURES = ("fig13_compare_errors.png", "fig14_compare_inputs.png")


def make_report(run_dir, out_dir=None, compare_dirs: Iterable = ()) -> list[Path]:
    """Draw the figures of ``run_dir`` into ``out_dir`` (default ``run_dir/figures``); return the files written."""
    columns, summary = load_run(run_dir)
    run = Run(run_dir, columns, summary)
    others = [Run(d, *load_run(d)) for d in compare_dirs]
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "figures"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"cannot create output folder {out}: {exc}") from exc
    F._plt()
    written: list[Path] = []
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        # all-NaN / constant columns make matplotlib warn about singular limits; the plots are still fine
        warnings.simplefilter("ignore", UserWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        F.fig05(run, out, written)
        F.fig06(run, out, written)
        F.fig07(run, out, written)
        F.fig08(run, out, written)
        # the filters smooth the virtual controls z_p (velocity) and z_a (body-rate): xi in m/s, rad/s and
        # eta_hat, a bound on dz/dt (27), in m/s^2, rad/s^2
        F.six_channels(run, "xi", r"\xi", "Fig. 9: command filter errors", "fig09_filter_errors.png", out, written,
                      ("m/s", "rad/s"))
        F.six_channels(run, "eta_hat", r"\hat\eta", "Fig. 10: adaptive laws of the filter",
                      "fig10_eta_hat.png", out, written, (r"m/s$^2$", r"rad/s$^2$"))
        F.fig11(run, out, written)
        F.fig12(run, out, written)
        F.envelope(run, out, written)
        F.simplex(run, out, written)
        if others:
            runs = [run, *others]
            F.fig13(runs, out, written)
            F.fig14(runs, out, written)
    return written


def report_command(run_dir: str, out: str | None, compare: list[str] | None) -> int:
    """CLI body of ``python -m offboard report``: print each written file; 0 on success, 2 on ReportError."""
    try:
        files = make_report(run_dir, out, list(compare or ()))
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for f in files:
        print(f)
    return 0


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="python -m offboard report",
                                          description="Draw the paper's figures (Figs. 5-14) of a run folder.")
    p.add_argument("run_dir", metavar="DIR", help="run folder with controller.csv (and summary.json)")
    p.add_argument("--out", default=None, metavar="OUT", help="output folder (default DIR/figures)")
    p.add_argument("--compare", nargs="*", default=[], metavar="DIR2",
                   help="other run folders to overlay (Figs. 13-14, e.g. the ft-do baseline)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return report_command(args.run_dir, args.out, args.compare)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())



def simplex_story(run_dir) -> Path | None:
    """``run_dir/figures/simplex_switch.png`` when the run's summary.json lists Simplex switches (the service draws
    it itself at the end of a flight, so the run folder tells the switch's story); None when there were none."""
    columns, summary = load_run(run_dir)
    if not summary.get("safety_switches"):
        return None
    out = Path(run_dir) / "figures"
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore", UserWarning)
        F.simplex(Run(run_dir, columns, summary), out, written)
    return written[0] if written else None
