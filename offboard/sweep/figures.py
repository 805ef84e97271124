"""The sweep's figures: the outcome map over the two map axes, per controller, and the RMS distributions.

**Outcome map** (``outcome_map.png``): one panel per controller; x and y are the spec's ``map`` axes (their values
in order, evenly spaced). A square holds every run with those two values: it is split into strips, one per
combination of the other axes and the repeats (in the grid's order, named under the panels), each coloured by its
run's outcome and lettered (T tracked, R recovered, H handed over, L lost, E the run failed, - not judged). With
more than 12 strips a square is sorted by outcome instead (a stacked fraction).

**RMS** (``rms.png``): per controller, every run's RMS position error over 10-30 s and 40-60 s (log scale), a dot
per run coloured by outcome over a box of the lot; runs that did not reach a window (handed over before it) are
counted under the axis.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Sequence

from ..runlog import OUTCOMES
from .spec import SweepSpec, toml_literal
from .table import RunRow

__all__ = ["outcome_map", "rms_figure", "COLOURS", "LETTERS"]

DPI = 110
COLOURS = {"tracked": "#2e7d32", "degraded": "#1e88e5", "recovered": "#1e88e5", "handed_over": "#fb8c00", "lost": "#c62828",
           "error": "#616161", "not_judged": "#bdbdbd"}
LETTERS = {"tracked": "T", "degraded": "D", "recovered": "R", "handed_over": "H", "lost": "L", "error": "E", "not_judged": "-"}
ORDER = OUTCOMES + ("not_judged", "error")
MAX_STRIPS = 12


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _label(v) -> str:
    return v if isinstance(v, str) else toml_literal(v)


def _rest_axes(spec: SweepSpec) -> list[str]:
    return [a.key for a in spec.axes if a.key not in spec.map_axes]


def _strip_names(spec: SweepSpec) -> list[str]:
    rest = _rest_axes(spec)
    combos = itertools.product(*(spec.axis(k).values for k in rest), range(spec.repeats))
    names = []
    for combo in combos:
        parts = [f"{k}={_label(v)}" for k, v in zip(rest, combo[:-1])]
        if spec.repeats > 1:
            parts.append(f"r{combo[-1]}")
        names.append(", ".join(parts))
    return names


def _square(ax, x: int, y: int, runs: list[RunRow]) -> None:
    if len(runs) > MAX_STRIPS:
        runs = sorted(runs, key=lambda r: ORDER.index(r.outcome))
    n = max(1, len(runs))
    w = 0.92 / n
    for i, r in enumerate(runs):
        left = x - 0.46 + i * w
        ax.add_patch(_rect(left, y - 0.46, w, 0.92, COLOURS[r.outcome]))
        if n <= MAX_STRIPS:
            ax.text(left + w / 2, y, LETTERS[r.outcome], ha="center", va="center", fontsize=8 if n < 6 else 6,
                    color="white", fontweight="bold")


def _rect(x, y, w, h, colour):
    from matplotlib.patches import Rectangle

    return Rectangle((x, y), w, h, facecolor=colour, edgecolor="white", linewidth=0.8)


def _grid_axes(spec: SweepSpec):
    keys = list(spec.map_axes)
    xs = spec.axis(keys[0]).values if keys else ("",)
    ys = spec.axis(keys[1]).values if len(keys) > 1 else ("",)
    return keys, xs, ys


def _panels(plt, n: int):
    cols = min(n, 2) if n <= 4 else min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axs = plt.subplots(rows, cols, figsize=(4.6 * cols, 3.9 * rows + 0.9), squeeze=False)
    for ax in axs.flat[n:]:
        ax.set_visible(False)
    return fig, list(axs.flat[:n])


def outcome_map(spec: SweepSpec, rows: Sequence[RunRow], path: Path) -> Path:
    """Draw the outcome map (module docstring) of ``rows`` into ``path``."""
    plt = _plt()
    keys, xs, ys = _grid_axes(spec)
    fig, axs = _panels(plt, len(spec.controllers))
    for ax, controller in zip(axs, spec.controllers):
        mine = [r for r in rows if r.controller == controller]
        for (i, xv), (j, yv) in itertools.product(enumerate(xs), enumerate(ys)):
            runs = [r for r in mine if (not keys or r.value(keys[0]) == xv)
                    and (len(keys) < 2 or r.value(keys[1]) == yv)]
            _square(ax, i, j, sorted(runs, key=lambda r: r.cell))
        ax.set_xlim(-0.55, len(xs) - 0.45)
        ax.set_ylim(-0.55, len(ys) - 0.45)
        ax.set_xticks(range(len(xs)), [_label(v) for v in xs])
        ax.set_yticks(range(len(ys)), [_label(v) for v in ys])
        ax.set_xlabel(keys[0] if keys else "")
        ax.set_ylabel(keys[1] if len(keys) > 1 else "")
        counts = {o: sum(1 for r in mine if r.outcome == o) for o in ORDER}
        ax.set_title(f"{controller}: " + ", ".join(f"{LETTERS[o]} {n}" for o, n in counts.items() if n),
                     fontsize=10)
        for side in ax.spines.values():
            side.set_visible(False)
    strips = _strip_names(spec)
    split = ("each square, left to right: " + " | ".join(strips)) if 1 < len(strips) <= MAX_STRIPS else (
        f"each square: {len(strips)} runs sorted by outcome" if len(strips) > 1 else "")
    handles = [_rect(0, 0, 1, 1, COLOURS[o]) for o in ORDER]
    fig.legend(handles, [f"{LETTERS[o]} {o.replace('_', ' ')}" for o in ORDER], loc="lower center", ncol=6,
               fontsize=8, frameon=False)
    fig.suptitle(f"sweep {spec.name}: outcome per run", fontsize=11)
    fig.text(0.5, 0.045, _wrap(split, 150), ha="center", fontsize=7.5)
    fig.tight_layout(rect=(0, 0.09, 1, 0.97))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width))


def _rms_panel(ax, spec: SweepSpec, rows: Sequence[RunRow], field: str, title: str) -> None:
    import numpy as np

    missing = []
    for i, controller in enumerate(spec.controllers):
        mine = [r for r in rows if r.controller == controller and r.ok]
        vals = [(getattr(r.figures, field), r.outcome) for r in mine if getattr(r.figures, field) is not None]
        missing.append(len([r for r in rows if r.controller == controller]) - len(vals))
        if vals:
            v = np.array([a for a, _ in vals])
            ax.boxplot([v], positions=[i], widths=0.5, showfliers=False,
                       medianprops={"color": "k"}, boxprops={"color": "0.5"}, whiskerprops={"color": "0.5"},
                       capprops={"color": "0.5"})
            jitter = (np.arange(len(v)) % 7 - 3) * 0.05
            ax.scatter(i + jitter, v, s=14, c=[COLOURS[o] for _, o in vals], zorder=3, edgecolors="none")
    ax.set_yscale("log")
    ax.set_xticks(range(len(spec.controllers)),
                  [f"{c}\n({m} without)" if m else c for c, m in zip(spec.controllers, missing)])
    ax.set_ylabel("RMS position error (m)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, axis="y", which="both", alpha=0.3)


def rms_figure(spec: SweepSpec, rows: Sequence[RunRow], path: Path) -> Path:
    """Draw the RMS distributions (module docstring) of ``rows`` into ``path``."""
    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(11, 4.4))
    _rms_panel(axs[0], spec, rows, "rms_position_10_30_m", "RMS position error, 10-30 s")
    _rms_panel(axs[1], spec, rows, "rms_position_40_60_m", "RMS position error, 40-60 s")
    handles = [_rect(0, 0, 1, 1, COLOURS[o]) for o in OUTCOMES]
    fig.legend(handles, [o.replace("_", " ") for o in OUTCOMES], loc="lower center", ncol=4, fontsize=8,
               frameon=False)
    fig.suptitle(f"sweep {spec.name}: RMS position error per run ({len(rows)} runs)", fontsize=11)
    fig.tight_layout(rect=(0, 0.06, 1, 0.96))
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
