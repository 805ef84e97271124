"""A flight through simbridge's stock PX4 loop (x500_autopilot.toml, ``--output attitude``, lockstep, ``--truth``) in
which a GCS-like client on simbridge's own socket may set the attitude P gains to 0 mid-flight (unsigned PARAM_SET
MC_ROLL_P = MC_PITCH_P = 0, in range), for the follow-monitor tests (issue 23, item 5) and the figure
(``bench/follow_figure.py``). Every process is ended by its own PID; every wait is bounded."""

from __future__ import annotations

import json
import re
import threading
import time
from pathlib import Path

from service_procs import Proc, free_port, wait_for

AIRFRAME = "configs/airframes/x500_autopilot.toml"
ENTERED = "armed and in OFFBOARD"
BOOT_TO_ENTRY_S = 1.0  # simbridge boots, is armed and enters OFFBOARD about 1 s in (its boot clock, lockstep)


def fly(tmp: Path, duration_s: float, zero_gains_after_s: float | None, follow: bool = True, mission="figure8",
        extra=()) -> dict:
    """The flight; with ``zero_gains_after_s`` the PARAM_SETs go out once the vehicle's clock (seen by the GCS as a
    ``--peer``) is about that far into the flight (the exact time is in simbridge's log: :func:`param_set_time_s`).
    Returns {code, summary, stderr, sim_stderr, truth, run, set}."""
    from pymavlink import mavutil

    port, sim_port, gcs_port = free_port(), free_port(), free_port()
    truth = tmp / "truth.csv"
    sim_args = ["--udp", port, "--bind", f"127.0.0.1:{sim_port}", "--peer", f"127.0.0.1:{gcs_port}", "--lockstep",
                "--config", AIRFRAME, "--truth", truth, "--timeout", 600]
    got: dict = {}
    # the GCS listens as a --peer (simbridge's streams tell it the vehicle's clock) and talks to simbridge's socket
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=250, source_component=190)

    def attack(svc: Proc) -> None:
        deadline = time.monotonic() + 300.0
        while time.monotonic() < deadline and svc.proc.poll() is None:  # bounded: 300 s at most
            m = gcs.recv_match(type=["ATTITUDE", "SYSTEM_TIME"], blocking=True, timeout=0.2)
            if m is not None and m.time_boot_ms >= 1000.0 * (BOOT_TO_ENTRY_S + zero_gains_after_s):
                break
        else:
            return
        out = mavutil.mavlink_connection(f"udpout:127.0.0.1:{sim_port}", source_system=250, source_component=190)
        try:
            for name in (b"MC_ROLL_P", b"MC_PITCH_P"):
                out.mav.param_set_send(1, 1, name, 0.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            got["set"] = True
        finally:
            out.close()

    with Proc("simbridge", sim_args, tmp, "sim") as sim:
        args = ["--udp", port, "--lockstep", "--config", AIRFRAME, "--output", "attitude", "--mission", mission,
                "--duration", duration_s, "--no-zenoh", "--out", tmp / "run",
                "--set", f"follow.enabled={'true' if follow else 'false'}", *extra]
        with Proc("offboard", args, tmp, "service", timeout_s=600) as svc:
            t = None
            if zero_gains_after_s is not None and wait_for(lambda: ENTERED in svc.stderr or svc.proc.poll()
                                                           is not None, 120.0):
                t = threading.Thread(target=attack, args=(svc,), daemon=True)
                t.start()
            code = svc.wait()
            if t is not None:
                t.join(10)
        sim.interrupt()
        gcs.close()
        sim.wait(30)
    path = tmp / "run" / "summary.json"
    assert path.exists(), svc.stderr[-3000:]
    sim_err = sim.stderr
    return {"code": code, "summary": json.loads(path.read_text()), "stderr": svc.stderr, "sim_stderr": sim_err,
            "truth": truth, "run": tmp / "run", "set": got.get("set", False)}


def param_set_time_s(sim_stderr: str) -> float | None:
    """The scenario time (s since offboard entry, the truth's and the run's clock) of simbridge's first MC_ROLL_P
    change, from its log lines ``simbridge[px4] t=12.345: ...`` (boot time)."""
    entry = None
    for line in sim_stderr.splitlines():
        m = re.search(r"t=([0-9.]+):", line)
        if m is None:
            continue
        if entry is None and "-> OFFBOARD" in line:
            entry = float(m.group(1))
        elif entry is not None and "param MC_ROLL_P" in line:
            return float(m.group(1)) - entry
    return None
