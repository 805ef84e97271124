"""The follow monitor's figure (docs/results/trust.md, issue 23 item 5): an unsigned PARAM_SET of
MC_ROLL_P = MC_PITCH_P = 0 mid-flight through simbridge's stock PX4 loop (x500_autopilot.toml, attitude output,
figure8, lockstep, realistic estimate), flown three ways, each judged on simbridge's ``--truth``:

* the follow monitor on (the file's default): the service falls back to body rates;
* the monitor off, x500.toml's supervisor on: handed over on the position-error limit;
* both off (what 2e0221c did without a supervisor): the vehicle flies away.

    python bench/follow_figure.py                 # writes docs/figures/follow_monitor.png, prints a table
    python bench/follow_figure.py --runs DIR      # keep the run folders (and re-plot from them with --plot-only)

Each flight is a simbridge and a service process on loopback (tests/follow_flight.py), ended by PID.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

CASES = {  # name -> (follow monitor, supervisor)
    "monitor on (falls back to body rates)": (True, True),
    "monitor off, supervisor on (hands over)": (False, True),
    "monitor off, supervisor off (2e0221c)": (False, False),
}
ZERO_AT_S, DURATION_S = 10.0, 25.0


def fly_all(runs: Path) -> None:
    from follow_flight import fly

    for k, (name, (follow, supervisor)) in enumerate(CASES.items()):
        d = runs / f"case{k}"
        d.mkdir(parents=True, exist_ok=True)
        r = fly(d, DURATION_S, ZERO_AT_S, follow=follow,
                extra=("--set", f"supervisor.enabled={'true' if supervisor else 'false'}"))
        (d / "sim_stderr.txt").write_text(r["sim_stderr"])
        print(f"{name}: exit {r['code']}, {r['summary']['stop_reason'] or 'flown to the end'}", flush=True)


def load_case(d: Path) -> dict:
    from follow_flight import param_set_time_s

    from offboard.report import load_run
    from offboard.report.truth import true_flight

    cols, _ = load_run(d / "run")
    s = json.loads((d / "run" / "summary.json").read_text())
    truth = np.loadtxt(d / "truth.csv", delimiter=",", skiprows=1, ndmin=2)
    t = np.asarray(cols["t_s"], float)
    ref = np.stack([np.asarray(cols[f"ref_pos_{a}"], float) for a in "xyz"], axis=1)
    # the reference the mission would have flown on, at the truth's times (past the run's end: the mission's plan)
    from offboard.config import load_config
    from offboard.mission import builtin_mission, start_mission

    src = start_mission(builtin_mission("figure8"), load_config(ROOT / "configs/airframes/x500_autopilot.toml"),
                        0.0, ref[0])
    planned = np.array([src.state(float(x)).position_m for x in truth[:, 0]])
    err = np.linalg.norm(truth[:, 1:4] - planned, axis=1)
    ev = s["follow_monitor"]["events"]
    return {"t": t, "ref": ref, "truth": truth, "err": err, "summary": s,
            "judged": true_flight(d / "run", d / "truth.csv"),
            "t_set": param_set_time_s((d / "sim_stderr.txt").read_text()),
            "fallback": ev[0]["t_s"] if ev else None, "end": float(t[-1])}


def plot(runs: Path, out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = {name: load_case(runs / f"case{k}") for k, name in enumerate(CASES)}
    print("| case | PARAM_SET (s) | service acts (s) | what it did | true max error after the PARAM_SET, while "
          "the service flew (m) | true max error to 25 s (m) | run outcome | true outcome |\n|---|---|---|---|---|"
          "---|---|---|")
    fig, (ax_xy, ax_e) = plt.subplots(1, 2, figsize=(12, 5))
    first = next(iter(cases.values()))
    ax_xy.plot(first["ref"][:, 0], first["ref"][:, 1], "k--", lw=1, label="reference (figure8)")
    for name, c in cases.items():
        tr, s = c["truth"], c["summary"]
        line, = ax_xy.plot(tr[:, 1], tr[:, 2], lw=1.2, label=name)
        after = tr[:, 0] >= c["t_set"]
        flown = after & (tr[:, 0] <= c["end"])
        acts = c["fallback"] if c["fallback"] is not None else s.get("handed_over_at_s")
        did = ("body rates" if c["fallback"] is not None else "hands over (hold)" if s.get("handed_over_at_s")
               else "goes on sending attitudes")
        ax_e.semilogy(tr[:, 0], np.maximum(c["err"], 1e-3), lw=1.2, color=line.get_color(), label=name)
        if acts is not None:
            ax_e.axvline(acts, color=line.get_color(), ls=":", lw=1)
        print(f"| {name} | {c['t_set']:.3f} | {'-' if acts is None else f'{acts:.3f}'} | {did} | "
              f"{c['err'][flown].max():.3f} | {c['err'][after].max():.3f} | {s['outcome']} | "
              f"{c['judged']['outcome']} |")
    ax_e.axvline(first["t_set"], color="k", lw=1, label="PARAM_SET MC_ROLL_P = MC_PITCH_P = 0")
    ax_xy.set_xlabel("x (m)")
    ax_xy.set_ylabel("y (m)")
    ax_xy.set_title("true trajectory (simbridge --truth), top view", fontsize=9)
    ax_xy.legend(fontsize=7, loc="best")
    span = max(8.0, float(np.abs(first["ref"][:, :2]).max()) * 1.6)
    ax_xy.set_xlim(-span, span)
    ax_xy.set_ylim(-span, span)
    ax_xy.set_aspect("equal")
    ax_e.set_xlabel("t (s, since offboard entry)")
    ax_e.set_ylabel("true distance to the mission's reference (m)")
    ax_e.set_title("x500 through the stock PX4 loop, attitude output, lockstep; dotted: the service acts", fontsize=9)
    ax_e.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"figure: {out}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=Path, default=None, help="keep the run folders here (default: a temporary one)")
    ap.add_argument("--plot-only", action="store_true", help="re-plot from --runs without flying")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures" / "follow_monitor.png")
    a = ap.parse_args(argv)
    if a.plot_only and a.runs is None:
        ap.error("--plot-only needs --runs")
    with tempfile.TemporaryDirectory(prefix="follow-") as tmp:
        runs = a.runs or Path(tmp)
        if not a.plot_only:
            fly_all(runs)
        plot(runs, a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
