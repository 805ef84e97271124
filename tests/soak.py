"""``make soak`` (issue 10): 10^6 fuzzed inputs (tests/mavlink_fuzz.py) against a simbridge process, and 10^6 against
a flying service; not part of ``make test`` (minutes, not seconds). Prints one JSON line per part and exits non-zero
if an assertion fails.

* **simbridge** (lockstep, signing on): unsigned, wrong-key and invalid datagrams from the client's port and from a
  stranger's, in chunks closed by a TIMESYNC barrier (simbridge answers in order, so each chunk was handled).
  Asserted: alive at every barrier; nothing moved (not armed, same mode, the clock still where it was, the
  parameters and a stream rate as they were); no handler error, no unpackable reply.
* **the service** (lockstep, paper scenario, torque output): a clean flight, then the same flight while two
  strangers send it fuzzed messages of every type it reads, with the vehicle's system id, and invalid datagrams.
  Asserted: it flew to the end (exit 0) and ``tracked``; nothing moved: the same RMS as the clean flight to the
  last bit, no implausible state taken, no re-entry; what it ignored is counted.

An *input* is one fuzzed message or one invalid datagram (a valid datagram holds 1-4 messages).
``SOAK_INPUTS`` (default 10^6) and ``SOAK_SEED`` change the amount and the traffic. Every loop is bounded in count
and time, and every process is ended by its PID.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import socket
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from mavlink_fuzz import FuzzTraffic  # noqa: E402
from service_procs import Proc, free_port, wait_for  # noqa: E402
from simbridge.options import DEFAULT_PARAMS  # noqa: E402
from simbridge.testing import SimbridgeProcess  # noqa: E402

from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
N_INPUTS = int(os.environ.get("SOAK_INPUTS", 1_000_000))
SEED = int(os.environ.get("SOAK_SEED", 0))
CHUNK = 250  # datagrams between two barriers (well under a loopback socket's buffer)
BARRIER = 0x5A5A_0000_0000
MAX_FLIGHTS = 10  # fuzzed flights until the service has had its inputs (each one the paper's 60 s, in lockstep)
ENTERED = "armed and in OFFBOARD"
# what the service reads from its vehicle (offboard/service/session.py, link.py), fuzzed with the vehicle's ids
SERVICE_READS = ("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "EXTENDED_SYS_STATE", "TIMESYNC", "COMMAND_ACK",
                 "STATUSTEXT", "PARAM_VALUE", "AUTOPILOT_VERSION", "SYS_STATUS")


def rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/statm") as f:
            return round(int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20, 1)
    except (OSError, ValueError):
        return None


def check(ok: bool, what: str) -> None:
    if not ok:
        raise AssertionError(what)


def _datagram(fz: FuzzTraffic, rng: random.Random, names=None, enc=None) -> bytes:
    """A fuzzed datagram: a valid one (of ``names``, signed by ``enc`` if given) or an invalid one. A message whose
    fuzzed field does not fit its wire type (the generator knows simbridge's types, not every message's) is left
    out and another one drawn (bounded)."""
    for _ in range(100):
        try:
            if rng.random() >= 0.75:
                return fz.invalid_datagram()
            return fz.valid_datagram(rng.choice(names) if names else None, enc=enc)
        except (struct.error, OverflowError, ValueError, TypeError):
            continue
    return fz.invalid_datagram()


def _count(data: bytes, parser) -> int:
    """Inputs in one datagram: its messages if it parses, else 1 (an invalid datagram)."""
    msgs = [m for m in (parser.parse_buffer(data) or []) if m.get_type() != "BAD_DATA"]
    return len(msgs) or 1


def _vehicle_state(sb) -> tuple:
    hb = sb.recv("HEARTBEAT", 3.0)
    check(hb is not None, "simbridge sends no HEARTBEAT")
    return bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), hb.custom_mode


def soak_simbridge(n: int, seed: int) -> dict:
    key = hashlib.sha256(b"soak key").digest()
    with tempfile.TemporaryDirectory(prefix="soak-") as tmp:
        (Path(tmp) / "key").write_bytes(key)
        with SimbridgeProcess(["--lockstep", "--no-disturbance", "--signing-key", str(Path(tmp) / "key")],
                              timeout_s=3600, signing_key=key) as sb:
            mav = sb.conn.mav
            mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
            t0 = sb.frame()[1].time_boot_ms
            before, params0 = _vehicle_state(sb), sb.params()
            rss0, wall0 = rss_mb(sb.proc.pid), time.monotonic()
            wrong = M.MAVLink(None, 255, 190)
            wrong.signing.secret_key, wrong.signing.sign_outgoing = hashlib.sha256(b"wrong").digest(), True
            wrong.signing.timestamp = 1 << 40
            fz, rng, parser = FuzzTraffic(seed), random.Random(seed), M.MAVLink(None, 1, 1)
            parser.robust_parsing = True
            other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            vehicle = sb.vehicle_address
            inputs = datagrams = k = 0
            try:
                while inputs < n and k < n:  # (k: a bound on the chunks, never reached)
                    for _ in range(CHUNK):
                        data = _datagram(fz, rng, enc=wrong if rng.random() < 0.4 else None)
                        (other if rng.random() < 0.5 else sb.conn.port).sendto(data, vehicle)
                        inputs += _count(data, parser)
                        datagrams += 1
                    mav.timesync_send(0, BARRIER + k)
                    got = sb.recv("TIMESYNC", 10.0, condition=lambda m, k=k: m.ts1 == BARRIER + k)
                    check(got is not None, f"simbridge stopped answering after {inputs} inputs:\n{sb.log()}")
                    k += 1
            finally:
                other.close()
            wall = time.monotonic() - wall0
            rss1 = rss_mb(sb.proc.pid)
            check(sb.proc.poll() is None, "simbridge died")
            check(_vehicle_state(sb) == before, "the vehicle's armed state or mode moved")
            check(sb.params() == params0, "a parameter moved")
            check(len(params0) == len(DEFAULT_PARAMS["px4"]), f"parameters before: {params0}")
            check(sb.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE) is not None, "no ACK")
            iv = sb.recv("MESSAGE_INTERVAL", 3.0)
            check(iv is not None and iv.interval_us == 20000, "the ATTITUDE stream's rate moved")
            mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
            check(sb.frame()[1].time_boot_ms == t0 + 1, "the vehicle's clock moved (a fuzzed setpoint got in)")
            stats = sb.stop()
    check(stats["handler_errors"] == 0 and stats["unpackable_messages"] == 0, f"errors: {stats}")
    check(stats["setpoints_accepted"] == 2, f"setpoints accepted: {stats['setpoints_accepted']} (2 are ours)")
    return {"part": "simbridge", "inputs": inputs, "datagrams": datagrams, "wall_s": round(wall, 1),
            "inputs_per_s": round(inputs / wall), "rss_mb": [rss0, rss1],
            "signature_rejected": stats["signature_rejected"], "bad_datagrams": stats["bad_datagrams"],
            "messages_handled": stats["messages"], "handler_errors": stats["handler_errors"]}


def _fuzz_service(port: int, n: int, seed: int, svc, sent: dict) -> None:
    """Two strangers' sockets, fuzz with the vehicle's ids, until ``n`` inputs or the service ends."""
    fz, rng = FuzzTraffic(seed, src=(1, 1)), random.Random(seed)
    parser = M.MAVLink(None, 1, 1)
    parser.robust_parsing = True
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    try:
        while sent["inputs"] < n and svc.proc.poll() is None and sent["datagrams"] < 10 * n:
            data = _datagram(fz, rng, SERVICE_READS)
            try:
                rng.choice(socks).sendto(data, ("127.0.0.1", port))
            except OSError:
                continue
            sent["inputs"] += _count(data, parser)
            sent["datagrams"] += 1
            if sent["datagrams"] % 64 == 0:
                time.sleep(0.001)  # ~20k datagrams/s at most: a flood the loop drains each step, not a full buffer
    finally:
        for s in socks:
            s.close()


def _flight(tmp: Path, name: str, n: int, seed: int) -> tuple[dict, dict, dict]:
    out = tmp / name
    args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--out", out, "--no-zenoh",
            "--no-tlog"]
    sent = {"inputs": 0, "datagrams": 0}
    rss = []
    with Proc("offboard", args, tmp, name, timeout_s=3600) as svc:
        check(wait_for(lambda: ENTERED in svc.stderr or svc.proc.poll() is not None, 120.0), "no offboard entry")
        rss.append(rss_mb(svc.proc.pid))
        t0 = time.monotonic()
        if n:
            fuzzer = threading.Thread(target=_fuzz_service, args=(args[3], n, seed, svc, sent), daemon=True)
            fuzzer.start()
            fuzzer.join(3600)
        sent["wall_s"] = round(time.monotonic() - t0, 1)
        rss.append(rss_mb(svc.proc.pid))
        code = svc.wait()
        err = svc.stderr
    check(code == 0, f"{name}: exit {code}\n{err[-3000:]}")
    return json.loads((out / "summary.json").read_text()), sent, {"rss_mb": rss}


def soak_service(n: int, seed: int) -> dict:
    """A clean flight, then fuzzed flights (the paper's 60 s each) until the service has had ``n`` inputs."""
    flights, total = [], {"inputs": 0, "datagrams": 0, "wall_s": 0.0}
    with tempfile.TemporaryDirectory(prefix="soak-svc-") as tmp:
        clean, _, _ = _flight(Path(tmp), "clean", 0, seed)
        for i in range(MAX_FLIGHTS):
            if total["inputs"] >= n:
                break
            fuzzed, sent, mem = _flight(Path(tmp), f"fuzzed{i}", n - total["inputs"], seed + 1 + i)
            check(fuzzed["outcome"] == "tracked" and fuzzed["ran_to_end"], f"flight {i}: outcome {fuzzed['outcome']}")
            check(fuzzed["rms_position_m"] == clean["rms_position_m"],
                  f"flight {i}: {fuzzed['rms_position_m']} != clean {clean['rms_position_m']}")
            check(fuzzed["state_messages_rejected"] == 0 and fuzzed["offboard_reentries"] == 0,
                  f"flight {i}: a fuzzed state got in")
            for k in total:
                total[k] += sent[k]
            flights.append({"inputs": sent["inputs"], "foreign_datagrams": fuzzed["link"]["foreign_datagrams"],
                            "rss_mb": mem["rss_mb"], "outcome": fuzzed["outcome"]})
    check(total["inputs"] >= n, f"{MAX_FLIGHTS} flights took only {total['inputs']} inputs")
    return {"part": "service", "inputs": total["inputs"], "datagrams": total["datagrams"],
            "wall_s": round(total["wall_s"], 1), "inputs_per_s": round(total["inputs"] / max(total["wall_s"], 1e-9)),
            "rms_position_m": clean["rms_position_m"], "flights": flights}


def main() -> int:
    t0 = time.monotonic()
    for part in (soak_simbridge, soak_service):
        try:
            r = part(N_INPUTS, SEED)
        except AssertionError as exc:
            print(json.dumps({"part": part.__name__, "failed": str(exc)[:4000]}), flush=True)
            return 1
        print(json.dumps(r), flush=True)
    print(json.dumps({"soak": "passed", "inputs_each": N_INPUTS, "seed": SEED,
                      "wall_s": round(time.monotonic() - t0, 1)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
