"""Full-loop benchmark (not a test): the 60 s paper flight over MAVLink in lockstep at 1 kHz, torque and attitude
outputs, beside the floor of a bare pymavlink exchange, measured back to back in the same run (issue 11).

  * floor        - a client and an echo process in the loop's shape (one SET_ACTUATOR_CONTROL_TARGET out,
                   ATTITUDE + LOCAL_POSITION_NED back in one datagram), pymavlink on both ends (mavutil on the
                   client, as a pymavlink program would), no plant, no controller: what the exchange alone costs;
  * floor, one CPU - the same with both ends pinned to one CPU, as the service pins a lockstep pair by default
                   (``[service] lockstep_cpu = "shared"``): a wake-up on the same CPU is cheaper than one across;
  * floor, pure-Python CRC - the same with pymavlink's fallback CRC (fastcrc hidden): what fastcrc is worth;
  * lockstep     - ``python -m offboard --sim --lockstep --output torque|attitude`` for the whole scenario (one CPU,
                   the default), and torque once more with ``lockstep_cpu = "any"``: wall time, us per step, p50 /
                   p99 of the step period (from the tlog), the CPU per step of the service and of simbridge.

Each flight is measured between two floors on the same CPUs (one, or the scheduler's), one just before and one just
after it, and its ratio ("x floor, bracketed") is to the mean of those two: this host's speed drifts by 10-30 % over
minutes, and a floor taken on one side only would carry that drift into the ratio.
Usage: python bench/bench_loop.py [--repeats N] [--quick] [--json FILE]
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from offboard.service.affinity import idlest_cpu  # noqa: E402

from common import (bench_parser, finish, PY, ROOT, fmt, flight_figures, free_port, machine, run_service, service_cmd,  # noqa: E402
                    stats, temp_dir)

NO_FASTCRC = "import sys\nif sys.argv[3] == 'python-crc':\n    sys.modules['fastcrc'] = None  # pymavlink's fallback\n"

ECHO = NO_FASTCRC + r"""
import os, socket
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import common as mavlink
port, reply_port = int(sys.argv[1]), int(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", port))
s.settimeout(30.0)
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

CLIENT = NO_FASTCRC + r"""
import json, os, socket, time
os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil
from pymavlink.dialects.v20 import common
echo_port, n = int(sys.argv[1]), int(sys.argv[2])
my_port = int(sys.argv[4])
conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{my_port}", source_system=255, source_component=191)
out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
mav = conn.mav
per = []
time.sleep(0.5)
t_start = time.perf_counter()
for k in range(n):
    t0 = time.perf_counter()
    buf = mav.set_actuator_control_target_encode(k, 0, 1, 1, [0.1, 0.2, 0.3, 0.5, 0, 0, 0, 0]).pack(mav)
    out.sendto(buf, ("127.0.0.1", echo_port))
    got = 0
    deadline = t0 + 1.0
    while got < 2 and time.perf_counter() < deadline:
        m = conn.recv_match(blocking=True, timeout=0.5)
        if m is not None and m.get_type() in ("ATTITUDE", "LOCAL_POSITION_NED"):
            got += 1
    per.append(time.perf_counter() - t0)
wall = time.perf_counter() - t_start
out.sendto(mav.command_long_encode(1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav), ("127.0.0.1", echo_port))
print(json.dumps({"wall_s": wall, "per_s": per, "crc": common.x25crc.__name__}))
"""


def floor(round_trips: int, crc: str = "fastcrc", one_cpu: bool = False) -> dict:
    """The bare exchange, ``round_trips`` times; ``crc`` "fastcrc" (as installed) or "python-crc"; ``one_cpu``: both
    ends pinned to one CPU, as the service pins a lockstep pair (``[service] lockstep_cpu = "shared"``)."""
    echo_port, my_port = free_port(), free_port()
    cpu = idlest_cpu(os.sched_getaffinity(0)) if one_cpu else None
    pin = (lambda: os.sched_setaffinity(0, {cpu})) if cpu is not None else None
    echo = subprocess.Popen([PY, "-c", ECHO, str(echo_port), str(my_port), crc], preexec_fn=pin)
    try:
        r = subprocess.run([PY, "-c", CLIENT, str(echo_port), str(round_trips), crc, str(my_port)], cwd=ROOT,
                           capture_output=True, text=True, timeout=600, preexec_fn=pin)
        if r.returncode != 0:
            raise RuntimeError(r.stderr[-2000:])
        res = json.loads(r.stdout)
    finally:
        try:
            echo.wait(timeout=10)
        except subprocess.TimeoutExpired:
            echo.kill()
            echo.wait(timeout=5)
    per = stats(x * 1e6 for x in res["per_s"])
    return {"crc": crc, "crc_class": res["crc"], "one_cpu": cpu is not None, "round_trips": round_trips, "wall_s": res["wall_s"],
            "us_per_round_trip": 1e6 * res["wall_s"] / round_trips, "median_us": per["median"], "p99_us": per["p99"]}


def lockstep(output: str, duration_s: float | None, cpu: str = "shared") -> dict:
    """One flight; besides the service's figures, simbridge's CPU per step (its ``--stats`` file: the CPU it spent
    serving, from its boot to its stop, so a little more than the flight's)."""
    with temp_dir("loop") as tmp:
        stats_file = Path(tmp) / "simbridge-stats.json"
        s = run_service(service_cmd(Path(tmp) / "run", output, lockstep=True, duration_s=duration_s,
                                    extra=(f"--sim-args=--stats {stats_file}", "--set",
                                           f"service.lockstep_cpu={cpu}")))
        fig = {"output": output, "lockstep_cpu": cpu, **flight_figures(s, Path(tmp) / "run")}
        try:
            sim_cpu_s = json.loads(stats_file.read_text()).get("cpu_time_s")
        except (OSError, ValueError):
            sim_cpu_s = None
        fig["sim_cpu_us_per_step"] = 1e6 * sim_cpu_s / fig["steps"] if sim_cpu_s else None
        return fig


def table(res: dict) -> str:
    """The rows of docs/results/speed.md: medians over the runs (range in brackets)."""
    rows = ["| what | runs | wall s | x real time | us per step (mean) | x floor (bracketed): mean; p50 | step p50 / p99 us "
            "| CPU us/step: service / simbridge |",
            "|---|---|---|---|---|---|---|---|"]
    for crc, one in (("fastcrc", True), ("fastcrc", False), ("python-crc", False)):
        fl = [f for f in res["floors"] if f["crc"] == crc and f.get("one_cpu", False) == one]
        if fl:
            us = [f["us_per_round_trip"] for f in fl]
            label = ("fastcrc" if crc == "fastcrc" else "pymavlink's pure-Python CRC") + \
                (", both ends on one CPU" if one else ", the scheduler's CPUs")
            rows.append(f"| floor: bare pymavlink exchange, {fl[0]['round_trips']} round trips ({label}) | {len(fl)} | "
                        f"{fmt(stats(f['wall_s'] for f in fl)['median'])} | - | {fmt(stats(us)['median'])} "
                        f"({fmt(min(us))}-{fmt(max(us))}) | - | {fmt(stats(f['median_us'] for f in fl)['median'])} / "
                        f"{fmt(stats(f['p99_us'] for f in fl)['median'])} | - |")
    for output, cpu in (("torque", "shared"), ("attitude", "shared"), ("torque", "any")):
        one = cpu == "shared"
        floor_us = stats(f["us_per_round_trip"] for f in res["floors"]
                         if f["crc"] == "fastcrc" and f.get("one_cpu", False) == one)["median"]
        fl = [f for f in res["lockstep"] if f["output"] == output and f.get("lockstep_cpu", "shared") == cpu]
        if not fl:
            continue
        wall = [f["wall_s"] for f in fl]
        us = [f["us_per_step"] for f in fl]
        ratio = f", {stats(us)['median'] / floor_us:.2f}x the median floor" if floor_us else ""
        pair = [f["floor_ratio"] for f in fl if f.get("floor_ratio")]
        pair_txt = f"{stats(pair)['median']:.2f} ({min(pair):.2f}-{max(pair):.2f})" if pair else "-"
        p50 = [f["p50_ratio"] for f in fl if f.get("p50_ratio")]
        if p50:
            pair_txt += f"; p50 {stats(p50)['median']:.2f} ({min(p50):.2f}-{max(p50):.2f})"
        sim_cpu = stats(f["sim_cpu_us_per_step"] for f in fl if f.get("sim_cpu_us_per_step"))["median"]
        where = "one CPU" if one else "the scheduler's CPUs"
        rows.append(f"| lockstep 1 kHz, {output}, {where} ({fl[0]['steps']} steps) | {len(fl)} | {fmt(stats(wall)['median'])} "
                    f"({fmt(min(wall))}-{fmt(max(wall))}) | {fmt(stats(f['realtime_factor'] for f in fl)['median'], 2)}"
                    f" | {fmt(stats(us)['median'])} ({fmt(min(us))}-{fmt(max(us))}){ratio} | {pair_txt} | "
                    f"{fmt(stats(f['period_p50_us'] for f in fl)['median'])} / "
                    f"{fmt(stats(f['period_p99_us'] for f in fl)['median'])} | "
                    f"{fmt(stats(f['service_cpu_us_per_step'] for f in fl)['median'])} / "
                    f"{fmt(sim_cpu) if sim_cpu else '-'} |")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = bench_parser(__doc__, "bench_loop.json", "one run, 20 s flights, 20000 round trips")
    ap.add_argument("--repeats", type=int, default=3, help="runs of (floor, torque, attitude) (default 3)")
    args = ap.parse_args(argv)
    repeats, duration, trips = (1, 20.0, 20000) if args.quick else (args.repeats, None, 60000)
    res = {"machine_before": machine(), "floors": [], "lockstep": []}
    for r in range(repeats):
        if r == 0:
            print("floor with pymavlink's pure-Python CRC ...", file=sys.stderr)
            res["floors"].append(floor(trips // 4, "python-crc"))
        # each flight between two floors on the same CPUs, measured just before and just after it: its ratio is
        # to their mean, so a drift of the machine's speed during the run moves both sides alike
        for one_cpu, flights in ((True, (("torque", "shared"), ("attitude", "shared"))), (False, (("torque", "any"),))):
            where = "both ends on one CPU" if one_cpu else "the scheduler's CPUs"
            print(f"run {r + 1}/{repeats}: floor ({trips} round trips, {where}) ...", file=sys.stderr)
            before = floor(trips, one_cpu=one_cpu)
            res["floors"].append(before)
            for output, cpu in flights:
                print(f"run {r + 1}/{repeats}: lockstep {output}, lockstep_cpu={cpu} ...", file=sys.stderr)
                fig = lockstep(output, duration, cpu)
                print(f"run {r + 1}/{repeats}: floor ({trips} round trips, {where}) ...", file=sys.stderr)
                after = floor(trips, one_cpu=one_cpu)
                res["floors"].append(after)
                fig["floor_before_us"], fig["floor_after_us"] = before["us_per_round_trip"], after["us_per_round_trip"]
                fig["floor_ratio"] = fig["us_per_step"] / (0.5 * (fig["floor_before_us"] + fig["floor_after_us"]))
                fig["p50_ratio"] = fig["period_p50_us"] / (0.5 * (before["median_us"] + after["median_us"]))
                res["lockstep"].append(fig)
                before = after
    return finish(res, table, args.json)


if __name__ == "__main__":
    sys.exit(main())
