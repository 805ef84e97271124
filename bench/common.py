"""Shared helpers of the benchmarks (not tests): the machine and commit a figure belongs to, free loopback ports,
the service run as a user runs it, tlog timing, percentiles, a CPU-bound neighbour ended by its PID.

Every process started here is ended by its own PID; every wait is bounded; only 127.0.0.1 is used (Zenoh with
multicast and gossip scouting off).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable
SETPOINT_IDS = (82, 139)  # SET_ATTITUDE_TARGET, SET_ACTUATOR_CONTROL_TARGET
SERVICE_SYSID = 255
sys.path.insert(0, str(ROOT))
from offboard.mavlink.udp import free_port  # noqa: E402  (the one free-port helper)
from offboard.runlog import git_commit  # noqa: E402  (the one commit reading)


def commit() -> str:
    """The commit measured (12 hex digits, ``+dirty`` with uncommitted changes; the run folder's own reading)."""
    return git_commit(ROOT) or "unknown"


def load() -> dict:
    """The machine's load now: os.getloadavg() and ``uptime``'s line."""
    try:
        up = subprocess.run(["uptime"], capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        up = ""
    one, five, fifteen = os.getloadavg()
    return {"load_1m": round(one, 2), "load_5m": round(five, 2), "load_15m": round(fifteen, 2), "uptime": up}


def machine() -> dict:
    return {"cores": os.cpu_count(), "python": platform.python_version(), "machine": platform.machine(),
            "commit": commit(), **load()}


def stats(values) -> dict:
    """median, p99, max, min and count of ``values`` (None for none)."""
    a = np.asarray(list(values), dtype=float)
    if a.size == 0:
        return {"n": 0, "median": None, "p99": None, "max": None, "min": None}
    return {"n": int(a.size), "median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(a.max()), "min": float(a.min())}


def tlog_setpoint_times_s(path: Path) -> np.ndarray:
    """The times (s) at which the service sent its setpoints, from a flight.tlog (each record: >Q microseconds,
    then one MAVLink frame)."""
    data = Path(path).read_bytes()
    times, off, n = [], 0, len(data)
    while off + 8 + 8 <= n:
        t_us = struct.unpack_from(">Q", data, off)[0]
        off += 8
        magic = data[off]
        if magic == 0xFD:
            length = data[off + 1] + 12 + (13 if data[off + 2] & 1 else 0)
            msgid = data[off + 7] | (data[off + 8] << 8) | (data[off + 9] << 16)
            sysid = data[off + 5]
        elif magic == 0xFE:
            length, msgid, sysid = data[off + 1] + 8, data[off + 5], data[off + 3]
        else:
            break
        if msgid in SETPOINT_IDS and sysid == SERVICE_SYSID:
            times.append(t_us * 1e-6)
        off += length
    return np.asarray(times)


def zenoh_config(folder: Path) -> Path:
    """A peer session listening on a free loopback TCP port, no scouting (so it never meets another's)."""
    p = Path(folder) / "zenoh-bench.json5"
    p.write_text(json.dumps({"mode": "peer", "listen": {"endpoints": [f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"]},
                             "connect": {"endpoints": []},
                             "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
    return p


def service_cmd(out_dir: Path, output: str = "torque", lockstep: bool = True, duration_s: float | None = None,
                zenoh: Path | None = None, extra=(), quiet: bool = True) -> list[str]:
    cmd = [PY, "-m", "offboard", "--sim", "--output", output, "--udp", str(free_port()), "--out", str(out_dir)]
    if quiet:
        cmd.append("--quiet")
    if lockstep:
        cmd.append("--lockstep")
    if duration_s is not None:
        cmd += ["--duration", f"{duration_s:g}"]
    cmd += ["--zenoh-config", str(zenoh)] if zenoh is not None else ["--no-zenoh"]
    return cmd + [str(a) for a in extra]


def run_service(cmd: list[str], env: dict | None = None, timeout_s: float = 900.0, lost_ok: bool = False,
                cwd: Path | None = None) -> dict:
    """Run one service (which starts and ends its own simbridge); its summary.json, plus ``process_wall_s``,
    ``launch_unix_s`` and ``exit_code``. Raises RuntimeError with the end of stderr if it failed (``lost_ok``: not
    when the vehicle was lost or handed over in flight, exit 2 or 1 with a summary: that is a result)."""
    out_dir = Path(cmd[cmd.index("--out") + 1])
    launch = time.time()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT if cwd is None else cwd, capture_output=True, text=True, timeout=timeout_s,
                          env=None if env is None else {**os.environ, **env})
    total = time.perf_counter() - t0
    summary = out_dir / "summary.json"
    if proc.returncode != 0 and not (lost_ok and proc.returncode in (1, 2) and summary.exists()):
        raise RuntimeError(f"{' '.join(cmd[2:])}: exit {proc.returncode}\n{proc.stderr[-3000:]}")
    s = json.loads(summary.read_text())
    s["process_wall_s"], s["launch_unix_s"], s["stderr"], s["exit_code"] = total, launch, proc.stderr, proc.returncode
    return s


def flight_figures(s: dict, out_dir: Path) -> dict:
    """What a lockstep benchmark reports of one flight: wall, per-step cost (mean, and p50 / p99 of the step
    period from the tlog), the service's CPU per step, the RMS figures."""
    steps = int(round(s["loop_rate_hz"] * s["wall_s"])) if s.get("loop_rate_hz") else s["setpoints_sent"]
    t = tlog_setpoint_times_s(out_dir / "flight.tlog")
    periods_us = np.diff(t[-steps:]) * 1e6 if len(t) > 2 else np.array([])
    per = stats(periods_us)
    return {"steps": steps, "wall_s": s["wall_s"], "sim_s": s["sim_s"], "realtime_factor": s["realtime_factor"],
            "us_per_step": 1e6 * s["wall_s"] / steps, "period_p50_us": per["median"], "period_p99_us": per["p99"],
            "period_max_us": per["max"], "service_cpu_us_per_step": 1e6 * s["cpu_s"] / steps if s.get("cpu_s") else None,
            "rms_position_m": s["rms_position_m"], "rms_attitude_rad": s.get("rms_attitude_rad"),
            "deadline_misses": s.get("deadline_misses"), "lockstep_resends": s.get("lockstep_resends"),
            "states_skipped": s.get("states_skipped")}


class CpuHog:
    """One CPU-bound process (a busy Python loop with a wall-clock limit), started and ended by its PID."""

    def __init__(self, limit_s: float = 600.0):
        self.limit_s = limit_s
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> "CpuHog":
        code = f"import time\nend = time.monotonic() + {self.limit_s}\nwhile time.monotonic() < end:\n    pass\n"
        self.proc = subprocess.Popen([PY, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return self

    def __exit__(self, *exc) -> None:
        p, self.proc = self.proc, None
        if p is None or p.poll() is not None:
            return
        os.kill(p.pid, signal.SIGTERM)
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            os.kill(p.pid, signal.SIGKILL)
            p.wait(timeout=5)


def temp_dir(prefix: str) -> tempfile.TemporaryDirectory:
    return tempfile.TemporaryDirectory(prefix=f"bench-{prefix}-")


def write_json(path: str | Path, res: dict) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=2, default=float) + "\n")
    print(f"written: {path}", file=sys.stderr)


def child_json(child: str, tree: Path, *args) -> dict:
    """Run the Python source ``child`` in a fresh process from the checkout ``tree`` (its own offboard and
    simbridge) with ``args``; its last stdout line as JSON, with the host's 1-min load at its start (``load_1m``)."""
    load = os.getloadavg()[0]
    out = subprocess.run([PY, "-c", child, str(tree), *map(str, args)], cwd=tree,
                         env={**os.environ, "PYTHONPATH": str(tree)}, capture_output=True, text=True, timeout=600,
                         check=True).stdout
    r = json.loads(out.strip().splitlines()[-1])
    r["load_1m"] = round(load, 2)
    return r


def fmt(x, nd: int = 1) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def bench_parser(doc: str, json_name: str, quick: str) -> argparse.ArgumentParser:
    """The start of every benchmark script's command line: its docstring as the help, ``--quick`` (``quick`` says
    what it cuts) and ``--json`` (default ``runs/<json_name>``); the script adds its own options."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help=quick)
    ap.add_argument("--json", default=str(ROOT / "runs" / json_name), help="where the figures go (default %(default)s)")
    return ap


def finish(res: dict, table, json_path) -> int:
    """The end of every benchmark script: the machine after, the table (``table(res)``), printed under the commit
    and the load before and after, and everything written to ``json_path``; exit code 0."""
    res["machine_after"] = machine()
    res["table"] = table(res)
    print(f"\ncommit {res['machine_before']['commit']}; load before: {res['machine_before']['uptime']}; "
          f"after: {res['machine_after']['uptime']}\n")
    print(res["table"])
    write_json(json_path, res)
    return 0
