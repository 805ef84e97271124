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
* ``fig13_compare_errors.png``, ``fig14_compare_inputs.png`` only with ``--compare``.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .control.types import ATTITUDE_AXES, AXES, CHANNELS, POSITION_AXES

__all__ = ["ReportError", "load_run", "make_report", "report_command", "main", "FIGURES", "COMPARE_FIGURES"]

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

DPI = 110
XYZ, EUL, AX6, CH4 = POSITION_AXES, ATTITUDE_AXES, AXES, CHANNELS
_GREEK = {"phi": r"$\phi$", "theta": r"$\theta$", "psi": r"$\psi$", "f": r"$f$"}
DEFAULT_JUMP_S = 30.0


class ReportError(ValueError):
    """A run folder cannot be read or reported."""


# ----------------------------------------------------------------------------------------------------- reading
def load_run(run_dir) -> tuple[dict[str, np.ndarray], dict]:
    """Read ``controller.csv`` (and ``summary.json`` if present) of a run folder.

    Returns ``(columns, summary)``: a dict column name -> 1-D float array, and the summary dict ({} if absent).
    Raises ReportError (with the path) if the folder or csv is missing or malformed.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise ReportError(f"run folder not found: {run_dir}")
    csv = run_dir / "controller.csv"
    if not csv.is_file():
        raise ReportError(f"no controller.csv in run folder: {csv}")
    try:
        with csv.open("r", encoding="utf-8") as fh:
            header = fh.readline().strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise ReportError(f"cannot read {csv}: {exc}") from exc
    if header.startswith("#"):
        header = header.lstrip("#").strip()
    names = [n.strip() for n in header.split(",")]
    if not header or any(not n for n in names) or _is_number(names[0]):
        raise ReportError(f"{csv}: first line is not a header of column names")
    if len(set(names)) != len(names):
        raise ReportError(f"{csv}: duplicate column names in header")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data": reported below instead
            data = np.loadtxt(csv, delimiter=",", skiprows=1, ndmin=2, dtype=float)
    except (ValueError, OSError) as exc:
        raise ReportError(f"{csv}: malformed data: {exc}") from exc
    if data.shape[0] == 0:
        raise ReportError(f"{csv}: no data rows")
    if data.shape[1] != len(names):
        raise ReportError(f"{csv}: header has {len(names)} columns but rows have {data.shape[1]}")
    columns = {n: data[:, i].copy() for i, n in enumerate(names)}
    if "t_s" not in columns:
        raise ReportError(f"{csv}: no t_s column")

    summary: dict = {}
    sj = run_dir / "summary.json"
    if sj.is_file():
        try:
            summary = json.loads(sj.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ReportError(f"{sj}: malformed summary: {exc}") from exc
        if not isinstance(summary, dict):
            raise ReportError(f"{sj}: summary is not a JSON object")
    return columns, summary


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


# ----------------------------------------------------------------------------------------------------- helpers
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


class _Run:
    """One loaded run with safe column access (missing columns read as NaN)."""

    def __init__(self, run_dir, columns: dict[str, np.ndarray], summary: dict):
        self.dir = Path(run_dir)
        self.c = columns
        self.s = summary
        self.t = columns["t_s"]
        self.n = len(self.t)
        self.label = str(summary.get("controller") or self.dir.name)
        self._scenario_cache: dict | None = None

    def has(self, name: str) -> bool:
        return name in self.c

    def __getitem__(self, name: str) -> np.ndarray:
        v = self.c.get(name)
        return v if v is not None else np.full(self.n, np.nan)

    @property
    def t_end(self) -> float:
        return float(np.nanmax(self.t)) if self.n else 0.0

    def _scenario(self) -> dict:
        """The run's scenario settings: config.json's [scenario] (written next to the csv), else {}."""
        if self._scenario_cache is None:
            self._scenario_cache = {}
            cj = self.dir / "config.json"
            try:
                sc = json.loads(cj.read_text(encoding="utf-8")).get("scenario") if cj.is_file() else None
            except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
                sc = None  # the figures do not need it: fall back to the paper's t = 30 s
            if isinstance(sc, dict):
                self._scenario_cache = sc
        return self._scenario_cache

    def jump_s(self) -> float | None:
        """Disturbance jump time if it falls inside the run (else None). From summary.json or config.json's
        scenario (disturbance_jump_s, disturbance), else the paper's 30 s."""
        sc = self._scenario()
        jump = self.s.get("disturbance_jump_s", sc.get("disturbance_jump_s", DEFAULT_JUMP_S))
        if self.s.get("disturbance", sc.get("disturbance")) is False:
            return None
        try:
            jump = float(jump)
        except (TypeError, ValueError):
            return None
        if not np.isfinite(jump) or self.n == 0 or not (float(np.nanmin(self.t)) < jump <= self.t_end):
            return None
        return jump

    def limits(self) -> tuple[float | None, list[float | None]]:
        lim = self.s.get("limits")
        thrust, torque = None, [None, None, None]
        if isinstance(lim, dict):
            thrust = _as_float(lim.get("thrust_N"))
            tq = lim.get("torque_N_m")
            if isinstance(tq, (list, tuple)) and len(tq) == 3:
                torque = [_as_float(v) for v in tq]
        return thrust, torque


def _as_float(v) -> float | None:
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if np.isfinite(f) else None


def _jump_line(ax, run: _Run, label: bool = False) -> None:
    j = run.jump_s()
    if j is not None:
        ax.axvline(j, color="k", ls="--", lw=0.9, alpha=0.7, label=f"disturbance jump t={j:g} s" if label else None)


def _safe_ylim(ax) -> None:
    """Avoid a degenerate y-range when a column is constant or all-NaN (matplotlib copes, but keep it tidy)."""
    lo, hi = ax.get_ylim()
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi - lo <= 0:
        ax.set_ylim(-1.0, 1.0)


def _finish(fig, path: Path, written: list[Path]) -> None:
    plt = _plt()
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    written.append(path)


def _sat_spans(t: np.ndarray, flag: np.ndarray) -> list[tuple[float, float]]:
    """Contiguous time spans where ``flag`` is set (>= 0.5)."""
    on = np.nan_to_num(flag, nan=0.0) >= 0.5
    if not on.any() or len(t) == 0:
        return []
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.01
    d = np.diff(np.concatenate([[0], on.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    # a span of a few 10 ms rows would be invisible on a 60 s axis: draw each at least 0.3 % of the run wide
    min_w = max(dt, 0.003 * float(t[-1] - t[0]))
    return [(float(t[a]), max(float(t[b]) + dt, float(t[a]) + min_w)) for a, b in zip(starts, ends)]


def _norm(run: _Run, names: Iterable[str]) -> np.ndarray:
    return np.sqrt(np.sum(np.stack([run[n] for n in names]) ** 2, axis=0))


# ----------------------------------------------------------------------------------------------------- figures
def _fig05(run: _Run, out: Path, written: list[Path]) -> None:
    plt = _plt()
    fig = plt.figure(figsize=(7.5, 6.0))
    ax = fig.add_subplot(111, projection="3d")
    ax.plot(run["ref_pos_x"], run["ref_pos_y"], run["ref_pos_z"], "r--", lw=1.4, label="reference $p_d$")
    ax.plot(run["pos_x"], run["pos_y"], run["pos_z"], "b-", lw=1.1, label="actual $p$")
    px, py, pz = run["pos_x"], run["pos_y"], run["pos_z"]
    if run.n and np.isfinite(px[0]) and np.isfinite(py[0]) and np.isfinite(pz[0]):
        ax.scatter([px[0]], [py[0]], [pz[0]], color="g", marker="o", s=25, label="start")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"Fig. 5: 3-D trajectory tracking ({run.label})")
    ax.legend(loc="upper left")
    _finish(fig, out / "fig05_trajectory_3d.png", written)


def _fig06(run: _Run, out: Path, written: list[Path]) -> None:
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    groups = (("(a) attitude", EUL, "e_att", "rad"), ("(b) position", XYZ, "e_pos", "m"))
    for r, (title, axes_names, prefix, unit) in enumerate(groups):
        for c, a in enumerate(axes_names):
            ax = axes[r, c]
            rho = run[f"rho_{a}"]
            ax.fill_between(run.t, -rho, rho, color="0.85", alpha=0.6, lw=0)
            ax.plot(run.t, rho, "r--", lw=1.0, label=r"$+\rho$ (upper)")
            ax.plot(run.t, -rho, "m--", lw=1.0, label=r"$-\rho$ (lower)")
            ax.plot(run.t, run[f"{prefix}_{a}"], "b-", lw=1.1, label=f"$e_{{{_GREEK.get(a, a).strip('$')}}}$")
            _jump_line(ax, run, label=(c == 0))
            ax.set_title(f"{title}: {_GREEK.get(a, a)}")
            ax.set_ylabel(f"error ({unit})")
            ax.grid(True, alpha=0.3)
            _safe_ylim(ax)
            if c == 0:
                ax.legend(fontsize=8, loc="upper right")
            if r == 1:
                ax.set_xlabel("t (s)")
    fig.suptitle(f"Fig. 6: tracking errors inside the adjustable envelope ({run.label})")
    _finish(fig, out / "fig06_errors_in_envelope.png", written)


def _fig07(run: _Run, out: Path, written: list[Path]) -> None:
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(13, 7), sharex=True)
    for c, a in enumerate(XYZ):
        ax = axes[0, c]
        ax.plot(run.t, run[f"ref_pos_{a}"], "r--", lw=1.3, label=f"${a}_d$")
        ax.plot(run.t, run[f"pos_{a}"], "b-", lw=1.0, label=f"${a}$")
        ax.set_ylabel(f"{a} (m)")
        ax.set_title(f"position {a}")
    for c, a in enumerate(EUL):
        ax = axes[1, c]
        g = _GREEK[a].strip("$")
        ax.plot(run.t, run[f"euler_d_filt_{a}"], "r--", lw=1.3, label=f"$\\hat{{{g}}}_d$ (filtered)")
        ax.plot(run.t, run[f"euler_{a}"], "b-", lw=1.0, label=f"${g}$")
        ax.set_ylabel(f"{_GREEK[a]} (rad)")
        ax.set_title(f"attitude {_GREEK[a]}")
        ax.set_xlabel("t (s)")
    for ax in axes.flat:
        _jump_line(ax, run)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        _safe_ylim(ax)
    fig.suptitle(f"Fig. 7: six-directional trajectory tracking ({run.label})")
    _finish(fig, out / "fig07_tracking.png", written)


def _fig08(run: _Run, out: Path, written: list[Path]) -> None:
    plt = _plt()
    thrust_max, torque_max = run.limits()
    fig, axes = plt.subplots(3, 2, figsize=(13, 9.5), sharex=True)
    ax = axes[0, 0]
    ax.plot(run.t, run["thrust_demand_N"], color="0.55", lw=1.0, label=r"demand $\tau_f$")
    ax.plot(run.t, run["thrust_N"], "b-", lw=1.1, label=r"applied sat($\tau_f$)")
    if thrust_max is not None:
        ax.axhline(thrust_max, color="r", ls=":", lw=1.0, label=f"limit {thrust_max:g} N")
    ax.set_ylabel("thrust (N)")
    ax.set_title("thrust")
    _clip_demand(ax, run.t, run["thrust_N"], run["thrust_demand_N"], thrust_max, "N", symmetric=False)
    for k, a in enumerate(EUL):
        ax = axes.flat[k + 1]
        g = _GREEK[a].strip("$")
        ax.plot(run.t, run[f"torque_demand_{a}"], color="0.55", lw=1.0, label=f"demand $\\tau_{{{g}}}$")
        ax.plot(run.t, run[f"torque_{a}"], "b-", lw=1.1, label="applied")
        lim = torque_max[k]
        if lim is not None:
            ax.axhline(lim, color="r", ls=":", lw=1.0, label=f"limit $\\pm${lim:g} N m")
            ax.axhline(-lim, color="r", ls=":", lw=1.0)
        ax.set_ylabel("torque (N m)")
        ax.set_title(f"torque {_GREEK[a]}")
        _clip_demand(ax, run.t, run[f"torque_{a}"], run[f"torque_demand_{a}"], lim, "N m", symmetric=True)
    # lumped disturbance estimate vs truth
    ax = axes[2, 0]
    for a, col in zip(XYZ, ("C0", "C1", "C2")):
        ax.plot(run.t, run[f"d_true_{a}"], color=col, ls="--", lw=1.0, label=f"$d_{a}$ true")
        ax.plot(run.t, run[f"d_hat_{a}"], color=col, lw=1.0, label=f"$\\hat d_{a}$")
    ax.set_ylabel(r"position disturbance (m/s$^2$)")
    ax.set_title(r"lumped disturbance, position: $\hat d$ vs $d$")
    ax.set_xlabel("t (s)")
    ax = axes[2, 1]
    for a, col in zip(EUL, ("C0", "C1", "C2")):
        g = _GREEK[a].strip("$")
        ax.plot(run.t, run[f"d_true_{a}"], color=col, ls="--", lw=1.0, label=f"$d_{{{g}}}$ true")
        ax.plot(run.t, run[f"d_hat_{a}"], color=col, lw=1.0, label=f"$\\hat d_{{{g}}}$")
    ax.set_ylabel(r"attitude disturbance (rad/s$^2$)")
    ax.set_title(r"lumped disturbance, attitude: $\hat d$ vs $d$")
    ax.set_xlabel("t (s)")
    for ax in axes.flat:
        _jump_line(ax, run)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best", ncol=2)
        _safe_ylim(ax)
    fig.suptitle(f"Fig. 8: control inputs and disturbance estimate ({run.label})")
    _finish(fig, out / "fig08_control_inputs.png", written)


def _clip_demand(ax, t, applied, demand, limit, unit, symmetric: bool) -> None:
    """If the unsaturated demand spikes far past what is applied (and the limit), zoom the y-axis onto the
    applied input and say where the demand went off-scale, instead of letting one spike flatten the plot."""
    fin_a = applied[np.isfinite(applied)]
    fin_d = np.isfinite(demand)
    if fin_a.size == 0 or not fin_d.any():
        return
    lo, hi = float(fin_a.min()), float(fin_a.max())
    if limit is not None:
        hi = max(hi, limit)
        lo = min(lo, -limit if symmetric else lo)
    span = max(hi - lo, abs(hi), abs(lo), 1e-9)
    dd = np.where(fin_d, demand, np.nan)
    d_hi, d_lo = float(np.nanmax(dd)), float(np.nanmin(dd))
    if d_hi <= hi + 1.5 * span and d_lo >= lo - 1.5 * span:
        return
    margin = 0.15 * span
    ax.set_ylim(lo - margin, hi + margin)
    k = int(np.nanargmax(np.abs(dd)))
    ax.text(0.01, 0.02, f"demand off-scale: peak {dd[k]:.3g} {unit} at t={t[k]:.2f} s "
            f"(range {d_lo:.3g}..{d_hi:.3g})", transform=ax.transAxes, fontsize=7, color="0.3",
            va="bottom", ha="left")


def _six_channels(run: _Run, prefix: str, symbol: str, title: str, fname: str, out: Path,
                  written: list[Path], units: tuple[str, str]) -> None:
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    for ax, a in zip(axes.flat, AX6):
        g = _GREEK.get(a, a).strip("$")
        ax.plot(run.t, run[f"{prefix}_{a}"], "b-", lw=1.0, label=f"${symbol}_{{{g}}}$")
        _jump_line(ax, run)
        ax.set_title(f"{_GREEK.get(a, a)}")
        ax.set_ylabel(f"${symbol}_{{{g}}}$ ({units[0] if a in XYZ else units[1]})")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        _safe_ylim(ax)
    for ax in axes[1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(f"{title} ({run.label})")
    _finish(fig, out / fname, written)


def _fig11(run: _Run, out: Path, written: list[Path]) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.step(run.t, run["neurons_pos"], where="post", color="b", lw=1.3, label="position SSNN $N_p$")
    ax.step(run.t, run["neurons_att"], where="post", color="r", lw=1.3, ls="--", label="attitude SSNN $N_a$")
    _jump_line(ax, run, label=True)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("number of neurons (-)")
    ax.set_title(f"Fig. 11: number of neurons ({run.label})")
    ax.grid(True, alpha=0.3)
    _safe_ylim(ax)
    lo, hi = ax.get_ylim()
    ax.set_ylim(min(lo, 0.0), hi + 1)
    ax.legend(loc="best")
    _finish(fig, out / "fig11_neurons.png", written)


def _fig12(run: _Run, out: Path, written: list[Path]) -> None:
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for ax, name, lab in zip(axes, ("wnorm_pos", "wnorm_att"), (r"$\|\hat W_p\|$", r"$\|\hat W_a\|$")):
        ax.plot(run.t, run[name], "b-", lw=1.1, label=lab)
        _jump_line(ax, run)
        ax.set_ylabel(f"{lab} (-)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
        _safe_ylim(ax)
    axes[0].set_title(f"Fig. 12: 2-norm of the SSNN weight estimates ({run.label})")
    axes[1].set_xlabel("t (s)")
    _finish(fig, out / "fig12_weight_norms.png", written)


def _envelope(run: _Run, out: Path, written: list[Path]) -> None:
    """delta_u of each channel and the envelopes it widens; spans where that channel saturates are shaded."""
    plt = _plt()
    # channel f widens the position envelopes (x, y, z); each torque its own attitude axis
    rho_of = {"f": XYZ, "phi": ("phi",), "theta": ("theta",), "psi": ("psi",)}
    unit_of = {"f": "N", "phi": "N m", "theta": "N m", "psi": "N m"}
    fig, axes = plt.subplots(2, 4, figsize=(15, 6.5), sharex=True)
    for c, ch in enumerate(CH4):
        spans = _sat_spans(run.t, run[f"sat_{ch}"])
        top, bot = axes[0, c], axes[1, c]
        top.plot(run.t, run[f"delta_u_{ch}"], "b-", lw=1.1, label=f"$\\delta u_{{{_GREEK[ch].strip('$')}}}$")
        top.set_title(f"channel {_GREEK[ch]}: $\\delta u$")
        top.set_ylabel(f"$\\delta u$ ({unit_of[ch]})")
        for a in rho_of[ch]:
            bot.plot(run.t, run[f"rho_{a}"], lw=1.1, label=f"$\\rho_{{{_GREEK.get(a, a).strip('$')}}}$")
        bot.set_title("envelope " + ", ".join(f"$\\rho_{{{_GREEK.get(a, a).strip('$')}}}$" for a in rho_of[ch]))
        bot.set_ylabel(r"$\rho$ (m)" if ch == "f" else r"$\rho$ (rad)")
        bot.set_xlabel("t (s)")
        for ax in (top, bot):
            for k, (a, b) in enumerate(spans):
                ax.axvspan(a, b, color="orange", alpha=0.45, lw=0, label="saturated" if k == 0 else None)
            _jump_line(ax, run)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=8, loc="best")
            _safe_ylim(ax)
        bot.set_yscale("log") if _positive(bot, run, rho_of[ch]) else None
    fig.suptitle(f"Envelope widening under input saturation: $\\delta u$ and $\\rho$ ({run.label})")
    _finish(fig, out / "envelope_delta_u.png", written)


def _positive(ax, run: _Run, axes_names) -> bool:
    v = np.concatenate([run[f"rho_{a}"] for a in axes_names])
    v = v[np.isfinite(v)]
    return v.size > 0 and bool(np.all(v > 0)) and float(v.max() / v.min()) > 10.0


def _fig13(runs: Sequence[_Run], out: Path, written: list[Path]) -> None:
    """Error norms of each run; left linear, right log scale (after the transient the runs differ by mm)."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(14, 7.5), sharex=True)
    longest = max(runs, key=lambda r: r.t_end)
    rows = (("(a) position subsystem", XYZ, "e_pos", r"$\|e_p\|$ (m)"),
            ("(b) attitude subsystem", EUL, "e_att", r"$\|e_\Theta\|$ (rad)"))
    for r, (title, names, prefix, ylab) in enumerate(rows):
        for k, run in enumerate(runs):
            v = _norm(run, [f"{prefix}_{a}" for a in names])
            for c in range(2):
                axes[r, c].plot(run.t, v, color=f"C{k % 10}", lw=1.1, label=run.label)
        for c, scale in enumerate(("linear", "log")):
            ax = axes[r, c]
            _jump_line(ax, longest, label=(r == 0 and c == 0))
            ax.set_title(f"{title}: tracking error norm ({scale} scale)")
            ax.set_ylabel(ylab)
            ax.grid(True, alpha=0.3, which="both")
            ax.legend(loc="best", fontsize=8)
            _safe_ylim(ax)
            if scale == "log" and _any_positive(ax):
                ax.set_yscale("log")
            if r == 1:
                ax.set_xlabel("t (s)")
    fig.suptitle("Fig. 13: tracking errors compared")
    _finish(fig, out / "fig13_compare_errors.png", written)


def _any_positive(ax) -> bool:
    for line in ax.get_lines():
        y = np.asarray(line.get_ydata(), dtype=float)
        if np.any(np.isfinite(y) & (y > 0)):
            return True
    return False


def _fig14(runs: Sequence[_Run], out: Path, written: list[Path]) -> None:
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(13, 7.5), sharex=True)
    names = (("thrust_N", "thrust", "N"), ("torque_phi", r"torque $\phi$", "N m"),
             ("torque_theta", r"torque $\theta$", "N m"), ("torque_psi", r"torque $\psi$", "N m"))
    for ax, (col_name, title, unit) in zip(axes.flat, names):
        for k, run in enumerate(runs):
            ax.plot(run.t, run[col_name], color=f"C{k % 10}", lw=1.0, label=run.label, alpha=0.9)
        _jump_line(ax, max(runs, key=lambda r: r.t_end))
        ax.set_title(title)
        ax.set_ylabel(f"{title.split()[0]} ({unit})")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        _safe_ylim(ax)
    for ax in axes[1]:
        ax.set_xlabel("t (s)")
    fig.suptitle("Fig. 14: applied control inputs compared")
    _finish(fig, out / "fig14_compare_inputs.png", written)


# ----------------------------------------------------------------------------------------------------- entry points
def make_report(run_dir, out_dir=None, compare_dirs: Iterable = ()) -> list[Path]:
    """Draw the figures of ``run_dir`` into ``out_dir`` (default ``run_dir/figures``); return the files written."""
    columns, summary = load_run(run_dir)
    run = _Run(run_dir, columns, summary)
    others = [_Run(d, *load_run(d)) for d in compare_dirs]
    out = Path(out_dir) if out_dir is not None else Path(run_dir) / "figures"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ReportError(f"cannot create output folder {out}: {exc}") from exc
    _plt()
    written: list[Path] = []
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        # all-NaN / constant columns make matplotlib warn about singular limits; the plots are still fine
        warnings.simplefilter("ignore", UserWarning)
        warnings.simplefilter("ignore", RuntimeWarning)
        _fig05(run, out, written)
        _fig06(run, out, written)
        _fig07(run, out, written)
        _fig08(run, out, written)
        # the filters smooth the virtual controls z_p (velocity) and z_a (body-rate): xi in m/s, rad/s and
        # eta_hat, a bound on dz/dt (27), in m/s^2, rad/s^2
        _six_channels(run, "xi", r"\xi", "Fig. 9: command filter errors", "fig09_filter_errors.png", out, written,
                      ("m/s", "rad/s"))
        _six_channels(run, "eta_hat", r"\hat\eta", "Fig. 10: adaptive laws of the filter",
                      "fig10_eta_hat.png", out, written, (r"m/s$^2$", r"rad/s$^2$"))
        _fig11(run, out, written)
        _fig12(run, out, written)
        _envelope(run, out, written)
        if others:
            runs = [run, *others]
            _fig13(runs, out, written)
            _fig14(runs, out, written)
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
    p.add_argument("--out", default=None, help="output folder (default DIR/figures)")
    p.add_argument("--compare", nargs="+", default=[], metavar="DIR2",
                   help="other run folders to compare against (Figs. 13-14)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return report_command(args.run_dir, args.out, args.compare)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
