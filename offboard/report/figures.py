"""The figures of a run, named after Liu et al. 2023, Section IV: Figs. 5-12 of one run, 13-14 comparing runs.

Each ``figNN(run, out, written)`` draws one PNG into ``out`` and appends its path to ``written``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from ..control.types import ATTITUDE_AXES, AXES, CHANNELS, POSITION_AXES
from .run import Run

DPI = 110
XYZ, EUL, AX6, CH4 = POSITION_AXES, ATTITUDE_AXES, AXES, CHANNELS
_GREEK = {"phi": r"$\phi$", "theta": r"$\theta$", "psi": r"$\psi$", "f": r"$f$"}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt



def _jump_line(ax, run: Run, label: bool = False) -> None:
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


def _norm(run: Run, names: Iterable[str]) -> np.ndarray:
    return np.sqrt(np.sum(np.stack([run[n] for n in names]) ** 2, axis=0))


# ----------------------------------------------------------------------------------------------------- figures
def fig05(run: Run, out: Path, written: list[Path]) -> None:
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


def fig06(run: Run, out: Path, written: list[Path]) -> None:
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


def fig07(run: Run, out: Path, written: list[Path]) -> None:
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


def fig08(run: Run, out: Path, written: list[Path]) -> None:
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


def six_channels(run: Run, prefix: str, symbol: str, title: str, fname: str, out: Path,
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


def fig11(run: Run, out: Path, written: list[Path]) -> None:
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


def fig12(run: Run, out: Path, written: list[Path]) -> None:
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


def envelope(run: Run, out: Path, written: list[Path]) -> None:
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


def _positive(ax, run: Run, axes_names) -> bool:
    v = np.concatenate([run[f"rho_{a}"] for a in axes_names])
    v = v[np.isfinite(v)]
    return v.size > 0 and bool(np.all(v > 0)) and float(v.max() / v.min()) > 10.0


def fig13(runs: Sequence[Run], out: Path, written: list[Path]) -> None:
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


def fig14(runs: Sequence[Run], out: Path, written: list[Path]) -> None:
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



def simplex(run: Run, out: Path, written: list[Path]) -> None:
    """The Simplex story (``simplex_switch.png``, only for a run whose summary.json lists safety switches): the
    position error norm, the tilt and the thrust, with the spans px4-pos flew shaded and each switch's reasons."""
    switches = run.s.get("safety_switches") or []
    if not switches:
        return
    plt = _plt()
    t, end = run.t, run.t_end
    tilt = np.arccos(np.clip(np.cos(run["euler_phi"]) * np.cos(run["euler_theta"]), -1.0, 1.0))
    panels = [(_norm(run, ("e_pos_x", "e_pos_y", "e_pos_z")), "|e_p| (m)"), (np.degrees(tilt), "tilt (deg)"),
              (run["thrust_N"], "thrust (N)")]
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for k, (ax, (y, label)) in enumerate(zip(axes, panels)):
        ax.plot(t, y, lw=0.9)
        for i, sw in enumerate(switches):
            a = float(sw["at_s"])
            b = float(sw["back_at_s"]) if sw.get("back_at_s") is not None else end
            ax.axvspan(a, b, color="tab:orange", alpha=0.25, label="px4-pos flies" if i == 0 else None)
            if k == 0:
                ax.annotate(", ".join(sw.get("reasons", [])), (a, 1.0), xycoords=("data", "axes fraction"),
                            fontsize=7, va="top", rotation=90)
        h = run.s.get("handed_over_at_s")
        if h is not None:
            ax.axvline(float(h), color="r", lw=1.0, label="handed over" if k == 0 else None)
        ax.set_ylabel(label)
        _safe_ylim(ax)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=8)
    axes[0].set_title(f"{run.label}: outcome {run.s.get('outcome')}, px4-pos {run.s.get('safety_s', 0):.2f} s "
                      f"in {len(switches)} switch(es)")
    axes[-1].set_xlabel("t (s)")
    _finish(fig, out / "simplex_switch.png", written)
