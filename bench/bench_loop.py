"""Full-loop benchmark (not a test): the 60 s paper scenario over MAVLink in lockstep, wall time, beside the floor
of a bare pymavlink exchange on this machine.

  * floor        - a client and an echo process in the same shape as the loop (one SET_ACTUATOR_CONTROL_TARGET
                   out, ATTITUDE + LOCAL_POSITION_NED back in one datagram), no plant, no controller, pymavlink on
                   both ends: what the transport alone costs per control period;
  * lockstep     - `python -m offboard --sim --lockstep --output torque` for the whole scenario, at 1 kHz and at
                   250 Hz control (`--control-rate 250`), wall time and real-time factor from its summary.

Usage: python bench/bench_loop.py [--repeats N] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("MAVLINK20", "1")

ECHO = r"""
import os, socket, sys
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink
port, reply_port = int(sys.argv[1]), int(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", port))
mav = mavlink.MAVLink(None, 1, 1)
t = 0
while True:
    data, addr = s.recvfrom(2048)
    msgs = mav.parse_buffer(data) or []
    if any(m.get_type() == "COMMAND_LONG" for m in msgs):
        break
    if not msgs:
        continue
    t += 1
    a = mavlink.MAVLink_attitude_message(t, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03).pack(mav)
    p = mavlink.MAVLink_local_position_ned_message(t, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3).pack(mav)
    s.sendto(a + p, ("127.0.0.1", reply_port))
"""


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def floor(round_trips: int) -> dict:
    from pymavlink import mavutil

    echo_port, my_port = free_port(), free_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{my_port}", source_system=255, source_component=191)
    proc = subprocess.Popen([sys.executable, "-c", ECHO, str(echo_port), str(my_port)])
    try:
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        mav = conn.mav
        time.sleep(0.5)
        per = np.empty(round_trips)
        t_start = time.perf_counter()
        for k in range(round_trips):
            t0 = time.perf_counter()
            buf = mav.set_actuator_control_target_encode(k, 0, 1, 1, [0.1, 0.2, 0.3, 0.5, 0, 0, 0, 0]).pack(mav)
            out.sendto(buf, ("127.0.0.1", echo_port))
            got = 0
            deadline = t0 + 1.0
            while got < 2 and time.perf_counter() < deadline:
                m = conn.recv_match(blocking=True, timeout=0.5)
                if m is not None and m.get_type() in ("ATTITUDE", "LOCAL_POSITION_NED"):
                    got += 1
            per[k] = time.perf_counter() - t0
        wall = time.perf_counter() - t_start
        out.sendto(mav.command_long_encode(1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav), ("127.0.0.1", echo_port))
    finally:
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=5)
        conn.close()
    return {"round_trips": round_trips, "wall_s": wall, "median_us": float(np.median(per) * 1e6),
            "p99_us": float(np.percentile(per, 99) * 1e6)}


def lockstep(rate_hz: float | None) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "offboard", "--sim", "--lockstep", "--output", "torque", "--no-zenoh",
               "--quiet", "--udp", str(free_port()), "--out", tmp]
        if rate_hz:
            cmd += ["--control-rate", str(rate_hz)]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=900)
        total = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(proc.stderr[-2000:])
        s = json.loads((Path(tmp) / "summary.json").read_text())
    return {"control_rate_hz": rate_hz or 1000.0, "steps": s["setpoints_sent"], "flight_wall_s": s["wall_s"],
            "process_wall_s": total, "sim_s": s["sim_s"], "realtime_factor": s["realtime_factor"],
            "rms_position_m": s["rms_position_m"], "envelope_violations": s["envelope_violations"],
            "service_step_us_median": s["step_time_us"]["median"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=2, help="lockstep runs per rate (default 2)")
    ap.add_argument("--json", default=str(ROOT / "runs" / "bench_loop.json"))
    args = ap.parse_args(argv)
    res = {"machine": {"cores": os.cpu_count(), "load_avg_1m": os.getloadavg()[0]}}
    print("floor: bare pymavlink exchange, 60000 round trips ...", file=sys.stderr)
    res["floor_1khz"] = floor(60000)
    res["lockstep"] = []
    for rate in (None, 250.0):
        for r in range(args.repeats):
            print(f"lockstep 60 s at {rate or 1000:g} Hz, run {r + 1}/{args.repeats} ...", file=sys.stderr)
            res["lockstep"].append(lockstep(rate))
    f = res["floor_1khz"]
    print(f"\n{'what':52s} {'wall s':>8s} {'x real time':>11s} {'per step us':>12s}")
    print(f"{'floor: 60000 bare pymavlink round trips':52s} {f['wall_s']:8.1f} {60.0 / f['wall_s']:11.2f} "
          f"{f['median_us']:12.1f}")
    for x in res["lockstep"]:
        name = f"lockstep 60 s scenario, {x['control_rate_hz']:g} Hz ({x['steps']} steps)"
        print(f"{name:52s} {x['flight_wall_s']:8.1f} {x['realtime_factor']:11.2f} "
              f"{1e6 * x['flight_wall_s'] / x['steps']:12.1f}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    print(f"written: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
