"""One client conversation, recorded: what an ArduPilot-speaking vehicle says on the wire (issue 22, the conformance
of simbridge's ArduPilot personality with the real ArduCopter SITL).

The same script talks to either: ``python tests/wire_transcript.py --target sitl`` (the real ArduCopter SITL,
found as tests/sitl.py finds it) or ``--target simbridge`` (``python -m simbridge --personality ardupilot``), and
prints the transcript as JSON (``--out FILE`` to keep it). :func:`differences` lists where two transcripts differ
on the points that matter to a client: identity and modes, streams without a request, the answers to rate requests
and the rates then streamed, parameters, the ACK of every command (good and bad), and what comes in which order.

Every wait is bounded; both vehicles are started and ended here, by PID; loopback only.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE), str(HERE.parent)]

import sitl  # noqa: E402
from offboard.mavlink.protocol import M  # noqa: E402  (MAVLink 2 before pymavlink.mavutil)

PARAMS = ("GUID_OPTIONS", "GUID_TIMEOUT", "SCHED_LOOP_RATE", "MOT_SPOOL_TIME", "DISARM_DELAY", "ARMING_CHECK",
          "MOT_THST_HOVER", "SYSID_THISMAV")
RATE_IDS = {"ATTITUDE": 30, "LOCAL_POSITION_NED": 32}
OTHER_STREAMS = {"EKF_STATUS_REPORT": 193, "SYS_STATUS": 1, "EXTENDED_SYS_STATE": 245}
GUIDED_NOGPS, LAND = 20, 9


class Client:
    """A pymavlink client on udpin 127.0.0.1:port that keeps the vehicle's clock and everything it heard."""

    def __init__(self, port: int):
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250, source_component=190,
                                               dialect="ardupilotmega")
        self.boot_ms, self.hb, self.events, self.counts = 0, None, [], {}
        self.t0 = time.monotonic()

    def note(self, kind: str, **what) -> None:
        self.events.append({"t_vehicle_s": round(self.boot_ms / 1000.0, 3), "kind": kind, **what})

    def pump(self, seconds: float, until=None):
        """Receive for up to ``seconds`` of wall time (or until ``until(msg)``); the message that ended it."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=min(0.05, max(0.0, end - time.monotonic())))
            if msg is None:
                continue
            t = msg.get_type()
            self.counts[t] = self.counts.get(t, 0) + 1
            if hasattr(msg, "time_boot_ms"):
                self.boot_ms = msg.time_boot_ms
            if t == "HEARTBEAT" and msg.get_srcComponent() == 1:
                if self.hb is not None and (msg.custom_mode, msg.base_mode & 128) != (self.hb.custom_mode,
                                                                                     self.hb.base_mode & 128):
                    self.note("HEARTBEAT", custom_mode=msg.custom_mode, armed=bool(msg.base_mode & 128))
                self.hb = msg
            elif t == "STATUSTEXT":
                self.note("STATUSTEXT", severity=msg.severity, text=msg.text)
            elif t == "COMMAND_ACK":
                self.note("COMMAND_ACK", command=msg.command, result=msg.result)
            if until is not None and until(msg):
                return msg
        return None

    def command(self, cmd: int, *params, wait_s: float = 1.5) -> int | None:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = self.pump(wait_s, lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd)
        return None if ack is None else int(ack.result)

    def param(self, name: str, value: float | None = None):
        if value is None:
            self.conn.mav.param_request_read_send(1, 1, name.encode(), -1)
        else:
            self.conn.mav.param_set_send(1, 1, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32)
        got = self.pump(1.5, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name)
        return None if got is None else float(got.param_value)

    def rates(self, names, vehicle_s: float = 2.0, wall_s: float = 4.0) -> dict:
        first, last, n = {}, {}, {k: 0 for k in names}

        def count(m):
            k = m.get_type()
            if k in n:
                n[k] += 1
                first.setdefault(k, self.boot_ms)
                last[k] = self.boot_ms
            return bool(first) and self.boot_ms - min(first.values()) >= vehicle_s * 1000

        self.pump(wall_s, count)
        return {k: round(1000.0 * (c - 1) / (last[k] - first[k]), 1) if c > 1 and last[k] > first[k] else 0.0
                for k, c in n.items()}


def converse(c: Client, ready_s: float = 120.0) -> dict:
    """The conversation (module docstring); a dict of what was said and measured."""
    out: dict = {}
    c.pump(30.0, lambda m: m.get_type() == "HEARTBEAT")
    hb = c.hb
    out["heartbeat"] = {"autopilot": hb.autopilot, "type": hb.type, "base_mode": hb.base_mode,
                        "custom_mode": hb.custom_mode, "system_status": hb.system_status,
                        "mavlink_version": hb.mavlink_version}
    c.counts.clear()
    c.pump(2.0)
    out["unrequested"] = sorted(k for k in c.counts if k not in ("BAD_DATA",))
    out["interval_answers"] = {}
    for name, mid in RATE_IDS.items():
        out["interval_answers"][name] = {f"{hz:g} Hz": c.command(511, mid, 1e6 / hz) for hz in (1000, 400, 333)}
    for name, mid in OTHER_STREAMS.items():
        out["interval_answers"][name] = {"5 Hz": c.command(511, mid, 2e5)}
    out["interval_answers"]["unknown id 60000"] = c.command(511, 60000, 1e5)
    out["params"] = {p: c.param(p) for p in PARAMS}
    t0 = time.monotonic()
    c.pump(ready_s, lambda m: m.get_type() == "LOCAL_POSITION_NED")
    out["local_position_after"] = {"wall_s": round(time.monotonic() - t0, 1), "vehicle_s": c.boot_ms / 1000.0}
    out["rates_hz"] = c.rates(("ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT", "EKF_STATUS_REPORT", "SYS_STATUS",
                               "EXTENDED_SYS_STATE"))
    out["acks"] = {
        "mode 99": c.command(176, 1, 99),
        "mode without CUSTOM flag": c.command(176, 0, GUIDED_NOGPS),
        "unknown command 31999": c.command(31999),
        "arm param1 = 2": c.command(400, 2),
    }
    out["params"]["GUID_OPTIONS set 8"] = c.param("GUID_OPTIONS", 8)
    c.pump(5.0)  # (prearm checks: once a second)
    mark = len(c.events)
    out["acks"]["GUIDED_NOGPS"] = c.command(176, 1, GUIDED_NOGPS)
    c.pump(2.5, lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == GUIDED_NOGPS)
    out["acks"]["arm"] = c.command(400, 1)
    c.pump(2.5, lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & 128)
    for _ in range(20):  # 1 s of wall time of level, thrust-0.05 setpoints (the service's spool-up)
        c.conn.mav.set_attitude_target_send(c.boot_ms, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.05)
        c.pump(0.05)
    out["acks"]["LAND"] = c.command(176, 1, LAND)
    out["acks"]["disarm"] = c.command(400, 0)
    c.pump(2.5, lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & 128)
    out["sequence"] = [{k: v for k, v in e.items() if k != "t_vehicle_s"} for e in c.events[mark:]]
    out["statustext"] = [e["text"] for e in c.events if e["kind"] == "STATUSTEXT"]
    return out


def record(target: str, speedup: float = 5.0) -> dict:
    """Start ``target`` ("sitl" or "simbridge"), converse, end it by its PID; the transcript."""
    port = sitl.free_udp_port()
    c = Client(port)  # (bound first: nothing the vehicle sends first is lost)
    proc = vehicle = None
    try:
        if target == "sitl":
            found = sitl.find_arducopter()
            if found.why:
                raise SystemExit(found.why)
            vehicle = sitl.arducopter(found, speedup, port=port).start()
        else:
            proc = subprocess.Popen([sys.executable, "-m", "simbridge", "--udp", str(port), "--personality",
                                     "ardupilot"], cwd=sitl.ROOT, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
        out = {"target": target, **converse(c)}
    finally:
        c.conn.close()
        if vehicle is not None:
            vehicle.stop()
        if proc is not None and proc.poll() is None:
            proc.send_signal(2)
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
    return out


# what a client relies on; the rest (STATUSTEXT wording, exact rates, boot timing) is reported, not compared
COMPARED = ("heartbeat.autopilot", "heartbeat.type", "heartbeat.custom_mode", "unrequested", "interval_answers",
            "params.GUID_OPTIONS", "params.GUID_TIMEOUT", "params.GUID_OPTIONS set 8", "acks")


def _get(d: dict, dotted: str):
    head, _, rest = dotted.partition(".")
    v = d.get(head)
    return v.get(rest) if rest and isinstance(v, dict) else v


def differences(real: dict, ours: dict) -> list[str]:
    """Where ``ours`` (simbridge) differs from ``real`` (the SITL) on the COMPARED points, one line each."""
    out = []
    for key in COMPARED:
        a, b = _get(real, key), _get(ours, key)
        if isinstance(a, dict) and isinstance(b, dict):
            for k in sorted(set(a) | set(b), key=str):
                if a.get(k) != b.get(k):
                    out.append(f"{key}.{k}: real {a.get(k)!r}, simbridge {b.get(k)!r}")
        elif a != b:
            out.append(f"{key}: real {a!r}, simbridge {b!r}")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--target", choices=("sitl", "simbridge", "both"), default="both")
    ap.add_argument("--speedup", type=float, default=5.0, help="the SITL's --speedup (default %(default)s)")
    ap.add_argument("--out", type=Path, help="write the transcript(s) as JSON here")
    a = ap.parse_args()
    got = {t: record(t, a.speedup) for t in (("sitl", "simbridge") if a.target == "both" else (a.target,))}
    if len(got) == 2:
        got["differences"] = differences(got["sitl"], got["simbridge"])
    text = json.dumps(got, indent=1, default=str)
    if a.out:
        a.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
