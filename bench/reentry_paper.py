"""Re-entry of the paper mission, repeated: the flight of ``tests/test_trust_reentry.py`` (simbridge in lockstep with
``--truth``, an on-path relay at the vehicle's address, a GCS-like client on simbridge's socket; a GCS mode change
to hold at ``--first`` s and back after 1 s of wall time, then a forged HEARTBEAT "hold" about 5 s of flight later),
for each personality and first-loss time, ``--repeats`` times. Per run: the true error (simbridge's truth against
the recorded reference) from the first "left offboard" on and over the whole flight, where it peaks, the lowest
height once airborne, the re-joins, and the controller's envelope, SSNN and filter state around each re-entry.

    nice -n 5 python bench/reentry_paper.py --repeats 5 --out /tmp/reentry   # writes results.json there

Ports: ``--port-base`` and up (two per run), loopback only; every process is ended by its PID (tests' helpers).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from test_trust_reentry import _fly  # noqa: E402  (the test's own flight, not a copy)

from offboard.report import load_run  # noqa: E402


def _around(cols, t: np.ndarray, t0: float, keys: list[str]) -> dict:
    """The largest |value| of each column in the 3 s after ``t0`` (the re-entry)."""
    sel = (t >= t0) & (t < t0 + 3.0)
    out = {}
    for k in keys:
        v = np.asarray(cols[k], float)[sel]
        out[k] = float(np.nanmax(np.abs(v))) if v.size else float("nan")
    return out


MODE = re.compile(r"t=([0-9.]+): mode (\S+) -> (\S+)")
OFFBOARD_MODES = ("OFFBOARD", "GUIDED_NOGPS")


def _mode_lags(sim_err: str, rejoins: list, t: np.ndarray, e: np.ndarray) -> list[dict]:
    """Per real mode change to hold (simbridge's log, its clock less the offboard entry's): how long before the
    service paused (its ``left_s``), and the largest true error recorded meanwhile (the mission flying on)."""
    changes = [(float(a), b, c) for a, b, c in MODE.findall(sim_err)]
    entry = next((x for x, _, c in changes if c in OFFBOARD_MODES), 0.0)
    out = []
    for x, b, c in changes:
        if b in OFFBOARD_MODES and c not in OFFBOARD_MODES:
            held = x - entry
            left = min((r["left_s"] for r in rejoins if r["left_s"] >= held - 0.01), default=None)
            if left is None:  # (the hand-over at the end of the flight)
                continue
            sel = (t >= held) & (t <= left + 1e-9)
            out.append({"held_s": round(held, 3), "paused_s": left, "lag_s": round(left - held, 3),
                        "max_true_error_in_lag_m": float(e[sel].max()) if sel.any() else float("nan")})
    return out


def analyse(tmp: Path, s: dict, err: str, truth_path: Path) -> dict:
    cols, _ = load_run(tmp / "run")
    t = np.asarray(cols["t_s"], float)
    ref = np.stack([np.asarray(cols[f"ref_pos_{a}"], float) for a in "xyz"], axis=1)
    truth = np.loadtxt(truth_path, delimiter=",", skiprows=1, ndmin=2)
    true_p = np.stack([np.interp(t, truth[:, 0], truth[:, i]) for i in (1, 2, 3)], axis=1)
    e = np.linalg.norm(true_p - ref, axis=1)
    rejoins = s.get("offboard_rejoins", [])
    first_left = rejoins[0]["left_s"] if rejoins else float("inf")
    after = t >= first_left
    airborne = np.flatnonzero(truth[:, 3] > 0.5)
    flown = truth[airborne[0]:np.searchsorted(truth[:, 0], t[-1])] if airborne.size else truth[:0]
    keys = [f"rho_{a}" for a in "xyz"] + [f"eps_{a}" for a in "xyz"] + [f"delta_u_{c}" for c in ("f",)] \
        + ["wnorm_pos", "thrust_demand_N"] + [f"e_pos_{a}" for a in "xyz"]
    keys = [k for k in keys if k in cols]
    return {
        "max_true_error_m": float(e.max()), "at_s": float(t[np.argmax(e)]),
        "max_true_error_after_loss_m": float(e[after].max()) if after.any() else float("nan"),
        "after_loss_at_s": float(t[after][np.argmax(e[after])]) if after.any() else float("nan"),
        "lowest_m": float(flown[:, 3].min()) if len(flown) else float("nan"),
        "lowest_after_loss_m": float(flown[flown[:, 0] >= first_left, 3].min())
        if len(flown) and (flown[:, 0] >= first_left).any() else float("nan"),
        "mission_delay_s": s.get("mission_delay_s"), "reentries": s.get("offboard_reentries"),
        "rejoins": [{k: r[k] for k in ("left_s", "reentered_s", "accepted", "mission_delay_s", "speed_m_s")}
                    for r in rejoins],
        "around_reentry": [_around(cols, t, r["reentered_s"], keys) for r in rejoins],
        "mode_lags": _mode_lags((tmp / "sim.err").read_text(), rejoins, t, e),
        "violations": s.get("violations", s.get("violations_total")), "outcome": s.get("outcome"),
    }


def _span(xs, fmt="{:.3f}") -> str:
    xs = [x for x in xs if x is not None and x == x]
    if not xs:
        return "-"
    lo, hi = min(xs), max(xs)
    return fmt.format(hi) if lo == hi else f"{fmt.format(lo)}-{fmt.format(hi)}"


def table(paths: list[Path]) -> str:
    """The markdown table of docs/results/reentry.md from results.json files: one row per controller, personality
    and first-loss time; the maxima over the repeats, the ranges of the rest."""
    rows = [r for p in paths for r in json.loads(Path(p).read_text())]
    head = ("| controller | personality | first loss asked at (s) | runs (exit 0) | first loss at (s) | pause after "
            "the vehicle's hold (s) | max true error from the first loss (m) | max true error, whole flight (m) "
            "| at (s) | lowest from the first loss (m) | mission late at the end (s) |\n|" + "---|" * 11)
    out = [head]
    keys = sorted({(r.get("controller", "ssnn-appc"), r["personality"], r["first_s"]) for r in rows},
                  key=lambda k: (k[0] != "ssnn-appc", k[1], k[2]))
    for c, p, f in keys:
        rs = [r for r in rows if (r.get("controller", "ssnn-appc"), r["personality"], r["first_s"]) == (c, p, f)]
        ok = [r for r in rs if "max_true_error_m" in r]
        worst = max(ok, key=lambda r: r["max_true_error_m"]) if ok else {}
        lags = [g["lag_s"] for r in ok for g in r.get("mode_lags", [])]
        out.append(f"| {c} | {p} | {f:g} | {len(rs)} ({sum(r.get('exit') == 0 for r in rs)}) | "
                   f"{_span([r['rejoins'][0]['left_s'] for r in ok if r['rejoins']], '{:.2f}')} | "
                   f"{_span(lags)} | {_span([max(r['max_true_error_after_loss_m'] for r in ok)] if ok else [])} | "
                   f"{_span([worst.get('max_true_error_m')])} | {_span([worst.get('at_s')], '{:.2f}')} | "
                   f"{_span([min(r['lowest_after_loss_m'] for r in ok)] if ok else [], '{:.2f}')} | "
                   f"{_span([r['mission_delay_s'] for r in ok], '{:.1f}')} |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--personality", nargs="+", default=["px4", "ardupilot"])
    ap.add_argument("--first", nargs="+", type=float, default=[5.0, 11.0], help="first loss at this mission time")
    ap.add_argument("--mission", default="paper")
    ap.add_argument("--controller", default="ssnn-appc", help="ssnn-appc or px4-pos (the baseline)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--duration", type=float, default=20.0, help="mission time flown (the test's: 20 s)")
    ap.add_argument("--port-base", type=int, default=25000)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--table", nargs="+", type=Path, help="print the markdown table of these results.json, fly nothing")
    a = ap.parse_args(argv)
    if a.table:
        print(table(a.table))
        return 0
    if a.out is None:
        ap.error("--out DIR is needed to fly")
    a.out.mkdir(parents=True, exist_ok=True)
    results_path = a.out / "results.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else []
    port = a.port_base
    for k in range(a.repeats):
        for pers in a.personality:
            for first in a.first:
                tmp = a.out / f"{a.mission}-{a.controller}-{pers}-{first:g}-{k}-{int(time.time())}"
                tmp.mkdir()
                t0 = time.monotonic()
                port_pair = (port, port + 1)
                port = a.port_base + (port + 2 - a.port_base) % 300
                try:
                    code, s, err, log, truth = _fly(tmp, pers, a.mission, first, port_pair, a.controller, a.duration)
                except Exception as exc:  # noqa: BLE001 - a flight that did not finish is reported, not hidden
                    results.append({"mission": a.mission, "personality": pers, "first_s": first, "repeat": k,
                                    "dir": str(tmp), "error": repr(exc)[:500]})
                    results_path.write_text(json.dumps(results, indent=1))
                    print(json.dumps(results[-1]), flush=True)
                    continue
                row = {"mission": a.mission, "controller": a.controller, "personality": pers, "first_s": first,
                       "repeat": k, "exit": code,
                       "script": log, "wall_s": round(time.monotonic() - t0, 1), "dir": str(tmp)}
                try:
                    row.update(analyse(tmp, s, err, truth))
                except Exception as exc:  # noqa: BLE001 - a run that cannot be analysed is reported, not hidden
                    row["error"] = repr(exc)
                results.append(row)
                results_path.write_text(json.dumps(results, indent=1))
                print(json.dumps({k2: row.get(k2) for k2 in ("personality", "first_s", "repeat", "exit",
                                  "max_true_error_m", "at_s", "max_true_error_after_loss_m", "after_loss_at_s",
                                  "lowest_m", "mission_delay_s", "rejoins", "mode_lags", "wall_s")}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
