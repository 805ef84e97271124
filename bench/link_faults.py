"""The loss/latency table of issue 10 (not a test): the paper scenario flown by the service in REAL TIME against the
built-in simbridge, whose link drops or delays datagrams (``--sim-args='--loss P'`` / ``'--delay-ms D'``, both
directions), one row per link, as Markdown.

Each row is one service run, ``python -m offboard --sim --output OUTPUT --sim-args=...`` (60 s, configs/paper.toml),
optionally with ``--set`` overrides (e.g. ``supervisor.enabled=true``, ``service.latency_compensation=off``). A row
records its outcome (summary.json ``outcome``: tracked, degraded, handed_over, lost), the RMS position error over
10-30 s / 40-60 s, the measured one-way delay and the prediction horizon, the loop's rate, and the machine's 1-min
load (/proc/loadavg) before and after the run.

Real time on a shared 2-core machine depends on the load: before a row the script waits (up to ``--wait-s``) for the
1-min load to fall under ``--max-load``, and a row whose load rose above it during the run is flown again (up to
``--repeats`` runs). Every attempt is kept in the JSON (``--json``) and the table marks the repeated rows.

Usage: python bench/link_faults.py [--rows clean loss5 ...] [--output attitude] [--set KEY=VALUE ...]
                                   [--max-load 2.0] [--repeats 3] [--out runs/link-faults] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from offboard.mavlink.udp import free_port  # noqa: E402  (the one free-port helper)


# row name -> (what the table says, simbridge fault arguments)
ROWS: dict[str, tuple[str, str]] = {
    "clean": ("clean", ""),
    "loss5": ("5 % loss", "--loss 0.05"),
    "loss10": ("10 % loss", "--loss 0.10"),
    "loss20": ("20 % loss", "--loss 0.20"),
    "delay5": ("5 ms delay", "--delay-ms 5"),
    "delay20": ("20 ms delay", "--delay-ms 20"),
}
RUN_TIMEOUT_S = 400.0  # one run: 60 s of flight plus start-up, compile-cache load and hand-back, with margin
LOAD_POLL_S = 10.0


def load1() -> float:
    with open("/proc/loadavg") as f:
        return float(f.read().split()[0])




def wait_for_load(max_load: float, wait_s: float) -> float:
    """Wait (bounded) for the 1-min load to fall under ``max_load``; the load when the wait ended."""
    end = time.monotonic() + wait_s
    while load1() > max_load and time.monotonic() < end:
        time.sleep(LOAD_POLL_S)
    return load1()


def fly(row: str, attempt: int, args, out_dir: Path) -> dict:
    """One service run of ``row``; its figures and loads."""
    label, faults = ROWS[row]
    run = out_dir / f"{row}-{attempt}"
    sim_args = f"{faults} --seed {attempt}".strip()
    cmd = [sys.executable, "-m", "offboard", "--sim", "--output", args.output, "--udp", str(free_port()),
           "--out", str(run), "--no-zenoh", "--quiet", f"--sim-args={sim_args}"]
    if args.duration is not None:
        cmd += ["--duration", str(args.duration)]
    for text in args.set:
        cmd += ["--set", text]
    before = load1()
    t0 = time.monotonic()
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    try:
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
        code, err = proc.returncode, proc.stderr
    except subprocess.TimeoutExpired as exc:  # subprocess.run kills the child it started
        code, err = None, f"timeout after {RUN_TIMEOUT_S:g} s: {exc}"
    r = {"row": row, "link": label, "sim_args": sim_args, "attempt": attempt, "exit": code,
         "load_before": before, "load_after": load1(), "wall_s": round(time.monotonic() - t0, 1), "run": str(run)}
    path = run / "summary.json"
    if not path.exists():
        r.update(outcome="no run", error=err.strip().splitlines()[-1:] if err else [])
        return r
    s = json.loads(path.read_text())
    lat = s.get("latency") or {}
    r.update(outcome=s.get("outcome"), rms=s.get("rms_position_m"), lost_at_s=s.get("lost_at_s"),
             reason=s.get("reason"), loop_rate_hz=s.get("loop_rate_hz"), states_skipped=s.get("states_skipped"),
             deadline_misses=s.get("deadline_misses"), handed_over_at_s=s.get("handed_over_at_s"),
             handover_reason=s.get("handover_reason"), delay_mean_ms=lat.get("delay_mean_ms"),
             horizon_mean_ms=lat.get("horizon_mean_ms"), rtt_ms=lat.get("rtt_ms"),
             compensation=lat.get("compensation"), violations=s.get("envelope_violations"))
    return r


def _num(v, fmt: str = "{:.3f}") -> str:
    return "-" if v is None else fmt.format(v)


def _outcome(r: dict) -> str:
    outcome = r.get("outcome") or "-"
    if outcome == "lost" and r.get("lost_at_s") is not None:
        outcome += f" at {r['lost_at_s']:.1f} s"
    if outcome == "handed_over" and r.get("handed_over_at_s") is not None:
        outcome += f" at {r['handed_over_at_s']:.1f} s ({r.get('handover_reason') or ''})"
    return outcome


def table(results: list[dict]) -> str:
    """Every attempt, one line each, in row order (a repeated row has several)."""
    lines = ["| link | RMS 10-30 / 40-60 (m) | outcome | delay / horizon (ms) | loop Hz | 1-min load before / "
             "after |", "|---|---|---|---|---|---|"]
    for row in ROWS:
        for r in (r for r in results if r["row"] == row):
            rms = r.get("rms") or {}
            lines.append(f"| {r['link']} | {_num(rms.get('10-30'))} / {_num(rms.get('40-60'))} | {_outcome(r)} | "
                         f"{_num(r.get('delay_mean_ms'), '{:.1f}')} / {_num(r.get('horizon_mean_ms'), '{:.1f}')} | "
                         f"{_num(r.get('loop_rate_hz'), '{:.0f}')} | {r['load_before']:.2f} / "
                         f"{r['load_after']:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rows", nargs="+", choices=list(ROWS), default=list(ROWS))
    p.add_argument("--output", default="attitude", choices=("attitude", "rates", "torque"))
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a --set for the service")
    p.add_argument("--duration", type=float, default=None, help="flight seconds (default: the scenario's 60)")
    p.add_argument("--max-load", type=float, default=2.0, help="fly a row only under this 1-min load (default 2)")
    p.add_argument("--wait-s", type=float, default=600.0, help="wait at most this long for the load (default 600)")
    p.add_argument("--repeats", type=int, default=3, help="runs of a row at most, while the load spiked (default 3)")
    p.add_argument("--out", default=str(ROOT / "runs" / "link-faults"))
    p.add_argument("--json", default=None, help="write every attempt here (default OUT/results.json)")
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rev = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    print(f"commit {rev.stdout.strip()}, output {args.output}, sets {args.set or 'none'}", flush=True)
    results = []
    for row in args.rows:
        for attempt in range(max(1, args.repeats)):
            wait_for_load(args.max_load, args.wait_s)
            r = fly(row, attempt, args, out)
            results.append(r)
            print(json.dumps(r), flush=True)
            if max(r["load_before"], r["load_after"]) <= args.max_load:
                break
    (Path(args.json) if args.json else out / "results.json").write_text(json.dumps(results, indent=1))
    text = table(results)
    (out / "table.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
