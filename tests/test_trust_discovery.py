"""Discovery that cannot be raced (issue 23, item 1), full loop over loopback: simbridge in lockstep and the service
in their own processes, a fake PX4 on its own socket (bounded in time, stopped by the test), every process ended by
its PID by the test that started it.

2e0221c took the first autopilot that *answered* as the vehicle: a fake PX4 on another port that answers
REQUEST_MESSAGE (ACK and AUTOPILOT_VERSION) before the vehicle does was flown (3,474 setpoints in 20 s) and the real
vehicle got nothing. Now the service listens on after the first answer and refuses to choose between two, naming
both, unless ``--vehicle-address`` (or ``--sysid``, where the ids differ) pins one; with signing only a signed
vehicle counts.
"""

from __future__ import annotations

import json
import socket
import threading
import time

import pytest

from hostile import M, frame
from service_procs import Proc, free_port

SETPOINTS = ("SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET")


class FakePX4(threading.Thread):
    """An impostor PX4 autopilot on its own port: HEARTBEATs at 20 Hz to the service's port, and every
    REQUEST_MESSAGE answered at once with COMMAND_ACK and AUTOPILOT_VERSION; counts what it got."""

    def __init__(self, port: int, sysid: int = 1, limit_s: float = 60.0):
        super().__init__(daemon=True)
        self.port, self.sysid = port, sysid
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.address = self.sock.getsockname()
        self.deadline = time.monotonic() + limit_s
        self.halt = threading.Event()
        self.got: dict[str, int] = {}
        self.enc = M.MAVLink(None)
        self.k = 0

    def _send(self, msg) -> None:
        self.k += 1
        try:
            self.sock.sendto(frame(msg, self.sysid, 1, self.k), ("127.0.0.1", self.port))
        except OSError:
            pass

    def run(self) -> None:
        parser = M.MAVLink(None)
        parser.robust_parsing = True
        next_beat = 0.0
        try:
            while not self.halt.is_set() and time.monotonic() < self.deadline:
                if time.monotonic() >= next_beat:
                    next_beat = time.monotonic() + 0.05
                    self._send(self.enc.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                                         M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, M.MAV_STATE_STANDBY))
                try:
                    data, _ = self.sock.recvfrom(65535)
                except OSError:
                    continue
                for m in parser.parse_buffer(data) or ():
                    t = m.get_type()
                    self.got[t] = self.got.get(t, 0) + 1
                    if t == "COMMAND_LONG" and m.command == M.MAV_CMD_REQUEST_MESSAGE:
                        self._send(self.enc.command_ack_encode(m.command, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190))
                        self._send(self.enc.autopilot_version_encode(0, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                                                     0, [0] * 18))
        finally:
            self.sock.close()

    def stop(self) -> "FakePX4":
        self.halt.set()
        self.join(5)
        return self

    @property
    def setpoints(self) -> int:
        return sum(self.got.get(t, 0) for t in SETPOINTS)


def _fly(tmp, extra=(), fake_sysid: int = 1, key=None, duration_s: float = 3.0):
    """The fake first, then simbridge (lockstep, its own known port), then the service with ``extra`` (a list, or a
    function of simbridge's address giving one). Returns (exit code, summary or None, service stderr, fake,
    simbridge stats, simbridge's address)."""
    port, sim_port = free_port(), free_port()
    stats = tmp / "stats.json"
    fake = FakePX4(port, fake_sysid)
    fake.start()
    signing = ["--signing-key", key] if key is not None else []
    try:
        with Proc("simbridge", ["--udp", port, "--bind", f"127.0.0.1:{sim_port}", "--lockstep", "--timeout", 120,
                                "--stats", stats, *signing], tmp, "sim") as sim:
            time.sleep(1.5)  # both autopilots beat before the service listens
            more = extra(("127.0.0.1", sim_port)) if callable(extra) else extra
            args = ["--udp", port, "--lockstep", "--output", "torque", "--duration", duration_s, "--no-zenoh",
                    "--out", tmp / "run", *signing, *[str(a) for a in more]]
            with Proc("offboard", args, tmp, "service", timeout_s=120) as svc:
                code = svc.wait()
            sim.interrupt()
            sim.wait(30)
    finally:
        fake.stop()
    summary = json.loads((tmp / "run" / "summary.json").read_text()) if (tmp / "run" / "summary.json").exists() \
        else None
    sim_stats = json.loads(stats.read_text()) if stats.exists() else {}
    return code, summary, svc.stderr, fake, sim_stats, ("127.0.0.1", sim_port)


@pytest.mark.parametrize("pin", [[], ["--sysid", "1"]], ids=["unpinned", "same-sysid"])
def test_two_answering_autopilots_are_refused_and_both_named(tmp_path, pin):
    """A fake PX4 (sysid 1, another port) that answers before the vehicle: the service flies neither, says that two
    autopilots answered, names both addresses and says how to pin one. --sysid 1 does not help when both are 1."""
    code, s, err, fake, sim_stats, sim_addr = _fly(tmp_path, pin)
    error = [line for line in err.splitlines() if line.startswith("error:")]
    assert code == 2 and len(error) == 1, err[-3000:]
    assert "2 autopilots answered" in error[0] and "--vehicle-address" in error[0], error[0]
    assert f"{sim_addr[0]}:{sim_addr[1]}" in error[0] and f"{fake.address[0]}:{fake.address[1]}" in error[0]
    assert fake.setpoints == 0, f"the fake was flown: {fake.got}"
    assert sim_stats.get("setpoints_accepted") == 0 and not sim_stats.get("armed"), sim_stats
    assert s is None, "nothing was flown"


@pytest.mark.parametrize("how", ["vehicle-address", "other-sysid"])
def test_a_pinned_vehicle_is_flown_and_the_fake_gets_nothing(tmp_path, how):
    """--vehicle-address HOST:PORT pins the vehicle (nothing else on the port is even asked), and so does --sysid
    where the fake's id differs: the real vehicle is flown to the end; the fake gets no setpoint."""
    if how == "vehicle-address":
        code, s, err, fake, sim_stats, _ = _fly(tmp_path, lambda a: ["--vehicle-address", f"{a[0]}:{a[1]}"])
    else:
        code, s, err, fake, sim_stats, _ = _fly(tmp_path, ["--sysid", "1"], fake_sysid=7)
    assert code == 0, err[-3000:]
    assert s["ran_to_end"] and s["sim_s"] == pytest.approx(3.0, abs=0.002)
    assert fake.setpoints == 0, fake.got
    if how == "vehicle-address":
        assert fake.got.get("COMMAND_LONG", 0) == 0, "the fake was not even asked"
    assert sim_stats["setpoints_accepted"] >= 3000


def test_with_signing_only_a_signed_vehicle_counts(tmp_path):
    """Signed: the unsigned fake answers too, but its messages never reach discovery (the link drops them before
    parsing), so the one signed vehicle is found and flown without a pin, and the fake gets nothing."""
    key = tmp_path / "key"
    key.write_bytes(bytes(range(32)))
    key.chmod(0o600)
    code, s, err, fake, sim_stats, _ = _fly(tmp_path, key=key)
    assert code == 0, err[-3000:]
    assert s["ran_to_end"] and s["sim_s"] == pytest.approx(3.0, abs=0.002) and "answered" not in err
    assert fake.setpoints == 0 and fake.got.get("COMMAND_LONG", 0) == 0, fake.got


def test_a_bad_vehicle_address_is_one_line(tmp_path):
    """--vehicle-address is checked before anything opens: a bad one is one line."""
    import subprocess
    import sys

    from service_procs import ROOT

    out = subprocess.run([sys.executable, "-m", "offboard", "--udp", str(free_port()), "--vehicle-address",
                          "localhost:99999", "--no-zenoh", "--out", str(tmp_path / "run")], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 2 and len(lines) == 1 and "--vehicle-address" in lines[0], out.stderr
