"""The sweep's markdown digest (``digest.md``): what ran, outcome counts, the map as text, RMS figures, failures."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Sequence

import numpy as np

from ..runlog import OUTCOMES
from .figures import LETTERS, ORDER, _label
from .progress import clock
from .result import SweepResult, invocations
from .spec import SweepSpec
from .table import RunRow

__all__ = ["write_digest", "outcome_counts"]


def outcome_counts(rows: Sequence[RunRow], controllers: Sequence[str]) -> dict[str, dict[str, int]]:
    """controller -> outcome (tracked, recovered, handed_over, lost, not_judged, error) -> runs."""
    return {c: {o: sum(1 for r in rows if r.controller == c and r.outcome == o) for o in ORDER}
            for c in controllers}


def _head(spec: "SweepSpec", result: "SweepResult") -> list[str]:
    rows = result.rows
    sim = [r.figures.simulated_s for r in rows if r.ok]
    full = max(sim, default=0.0)
    short = [s for s in sim if s < full - 1e-9]
    flown = f"{full:g} s by {len(sim) - len(short)} runs" + (
        f", {min(short):g}-{max(short):g} s by {len(short)} that ended early (handed over, or stopped)" if short
        else "")
    if spec.duration_s is None:
        dur = "the mission's own length, as `simulate` flies it"
    else:
        dur = f"**{spec.duration_s:g} s, set by the spec's `duration_s`** (not the mission's own length)"
    commits = sorted({r.commit for r in rows if r.commit})
    lines = [f"# Sweep `{spec.name}`", "",
             f"- spec: `{spec.path.name}`; base config `{spec.config.name}`; mission `{Path(spec.mission).name}`",
             f"- duration: {dur}; simulated: {flown if sim else '-'}",
             f"- controllers: {', '.join(spec.controllers)}; repeats per cell: {spec.repeats} (repeat r sets "
             f"{', '.join(spec.repeat_seeds) or 'no seed'} to {spec.seed} + r)",
             f"- every run: {', '.join(f'`--set {s}`' for s in spec.fixed) or 'no extra --set'}",
             "- axes:"]
    for a in spec.axes:
        lines.append(f"  - `{a.key}`: {', '.join(_label(v) for v in a.values)} ({a.how})")
    calls = invocations(result.out)
    done = "; ".join(f"{clock(c.wall_s)} ({c.executor}): ran {c.ran}, skipped {c.skipped}"
                     + (", interrupted" if c.interrupted else "") for c in calls if c.ran or c.interrupted)
    lines += [f"- runs: {len(rows)} of {spec.n_cells}; {sum(r.wall_s for r in rows) / 60:.1f} min of run wall "
              f"time in all (summed over runs)",
              f"- invocations that ran cells: {done or 'none'}; wall time in all "
              f"{clock(sum(c.wall_s for c in calls))}",
              f"- code: commit {', '.join(f'`{c}`' for c in commits) or 'unknown'}", ""]
    return lines


def _counts_table(spec: "SweepSpec", rows: Sequence[RunRow]) -> list[str]:
    counts = outcome_counts(rows, spec.controllers)
    head = ["controller"] + [o.replace("_", " ") for o in ORDER] + ["runs"]
    lines = ["## Outcomes", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c, n in counts.items():
        lines.append(f"| {c} | " + " | ".join(str(n[o]) for o in ORDER) + f" | {sum(n.values())} |")
    return lines + [""]


def _map_text(spec: "SweepSpec", rows: Sequence[RunRow]) -> list[str]:
    keys = list(spec.map_axes)
    if not keys:
        return []
    xs = spec.axis(keys[0]).values
    ys = spec.axis(keys[1]).values if len(keys) > 1 else ("",)
    lines = ["## Outcome map", "", "![outcome map](outcome_map.png)", "",
             f"Letters per run ({', '.join(f'{v} {k}' for k, v in LETTERS.items())}), in the grid's order of the "
             f"other axes and repeats. Rows: `{keys[1] if len(keys) > 1 else '-'}`, columns: `{keys[0]}`.", ""]
    for c in spec.controllers:
        lines += [f"**{c}**", "", "| | " + " | ".join(_label(x) for x in xs) + " |", "|---|" + "---|" * len(xs)]
        for y in reversed(ys):
            cells = []
            for x in xs:
                runs = sorted((r for r in rows if r.controller == c and r.value(keys[0]) == x
                               and (len(keys) < 2 or r.value(keys[1]) == y)), key=lambda r: r.cell)
                cells.append("".join(LETTERS[r.outcome] for r in runs) or " ")
            lines.append(f"| {_label(y)} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _stats(v: list[float]) -> str:
    if not v:
        return "- | - | -"
    a = np.asarray(v)
    return f"{np.median(a):.4g} | {np.percentile(a, 90):.4g} | {a.max():.4g}"


def _rms_table(spec: "SweepSpec", rows: Sequence[RunRow]) -> list[str]:
    lines = ["## RMS position error", "", "![RMS distributions](rms.png)", "",
             "Over the runs that flew the window (m): all of them, and those that ended tracked or recovered.", "",
             "| controller | window | runs | median | p90 | max | tracked/recovered runs | their median |",
             "|---|---|---|---|---|---|---|---|"]
    for c, (field, label) in itertools.product(spec.controllers, (("rms_position_10_30_m", "10-30 s"),
                                                                  ("rms_position_40_60_m", "40-60 s"))):
        ok = [r for r in rows if r.controller == c and r.ok and getattr(r.figures, field) is not None]
        good = [getattr(r.figures, field) for r in ok if r.outcome in ("tracked", "degraded", "recovered")]
        med = f"{np.median(good):.4g}" if good else "-"
        lines.append(f"| {c} | {label} | {len(ok)} | {_stats([getattr(r.figures, field) for r in ok])} | "
                     f"{len(good)} | {med} |")
    return lines + [""]


def _failures(rows: Sequence[RunRow]) -> list[str]:
    bad = [r for r in rows if not r.ok]
    if not bad:
        return ["## Failures", "", "None: every cell ran.", ""]
    lines = ["## Failures", "", f"{len(bad)} run(s) failed (recorded in results.csv, column `error`; a rerun "
                                "tries them again):", ""]
    for r in bad[:20]:
        vals = ", ".join(f"{k}={_label(v)}" for k, v in r.values)
        lines.append(f"- cell {r.cell}, {r.controller}, {vals}: {r.error}")
    if len(bad) > 20:
        lines.append(f"- ... and {len(bad) - 20} more")
    return lines + [""]


def write_digest(result: "SweepResult", path: Path, extra_rows: int = 0) -> Path:
    spec, rows = result.spec, result.rows
    lines = _head(spec, result) + _counts_table(spec, rows) + _map_text(spec, rows) + _rms_table(spec, rows)
    lines += _failures(rows)
    if extra_rows:
        lines += [f"results.csv also keeps {extra_rows} row(s) of cells that are not in this spec (an earlier "
                  "version of it); they are not counted here.", ""]
    lines += ["Outcomes (summary.json `outcome`): " + ", ".join(OUTCOMES) + "; `not judged`: the run ended "
              "before `[outcome] settle_s`; `error`: the run did not run (see Failures)."]
    path.write_text("\n".join(lines) + "\n")
    return path
