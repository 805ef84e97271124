"""Helpers for programs and tests that drive a simbridge *process* over loopback with plain pymavlink.

``with SimbridgeProcess(["--lockstep"]) as sb: sb.conn.recv_match(...)`` starts ``python -m simbridge`` on a free
loopback port with a wall-clock ``--timeout`` safety net, opens a ``mavutil`` ``udpin:`` connection on that port,
waits for the first HEARTBEAT, and on exit terminates the process by its own PID (then kills it if it lingers).
Every receive loop here is bounded in count and time (docs/design.md §9).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from collections import deque
from pathlib import Path

import offboard.mavlink.protocol  # noqa: F401  (selects MAVLink 2 before mavutil is imported)
from offboard.mavlink.udp import free_port  # noqa: E402
from pymavlink import mavutil  # noqa: E402

__all__ = ["free_port", "free_udp_port", "SimbridgeProcess", "ROOT"]

ROOT = Path(__file__).resolve().parents[1]


free_udp_port = free_port  # (the name the tests have used: a UDP port is free_port's default)


class SimbridgeProcess:
    def __init__(self, args=(), timeout_s: float = 90.0, wait_heartbeat_s: float = 30.0, signing_key: bytes | None = None,
                 source_system: int = 255, source_component: int = 190):
        self.args = list(args)
        self.timeout_s = timeout_s
        self.wait_heartbeat_s = wait_heartbeat_s
        self.client_key = signing_key
        self.source = (source_system, source_component)
        self.proc: subprocess.Popen | None = None
        self.conn = None
        self.heartbeat = None
        self._tmp = tempfile.TemporaryDirectory(prefix="simbridge-")
        self.stats_path = Path(self._tmp.name) / "stats.json"
        self.stderr_path = Path(self._tmp.name) / "stderr.log"
        self.stats: dict | None = None
        self.history: deque = deque(maxlen=20000)  # every message any helper here received, in order

    def __enter__(self) -> "SimbridgeProcess":
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def start(self) -> None:
        port = free_udp_port()
        self.port = port
        # the client binds first, so simbridge's first datagrams find a listener
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=self.source[0],
                                               source_component=self.source[1])
        if self.client_key is not None:
            self.conn.setup_signing(self.client_key, sign_outgoing=True)
        cmd = [sys.executable, "-m", "simbridge", "--udp", str(port), "--timeout", str(self.timeout_s),
               "--stats", str(self.stats_path)] + self.args
        self._stderr = open(self.stderr_path, "w")
        env = dict(os.environ)
        env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=self._stderr, env=env)
        self.heartbeat = self.recv("HEARTBEAT", timeout=self.wait_heartbeat_s)
        if self.heartbeat is None:
            raise RuntimeError(f"no HEARTBEAT from simbridge within {self.wait_heartbeat_s} s:\n{self.log()}")

    def stop(self) -> dict | None:
        """Terminate our process (by its PID), wait, kill if needed; read the stats it wrote on exit."""
        if self.proc is not None:
            if self.proc.poll() is None:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait(timeout=10)
            self.proc = None
        if getattr(self, "_stderr", None) is not None:
            self._stderr.close()
            self._stderr = None
        if self.conn is not None:
            self.conn.close()
            self.conn = None
        if self.stats is None and self.stats_path.exists():
            try:
                self.stats = json.loads(self.stats_path.read_text())
            except ValueError:
                self.stats = None
        return self.stats

    @property
    def vehicle_address(self) -> tuple[str, int]:
        """Where simbridge's datagrams come from (its socket), as learnt by the udpin connection."""
        clients = list(getattr(self.conn, "clients", ()))
        if not clients:
            raise RuntimeError("no datagram from simbridge yet")
        return clients[-1]

    def log(self) -> str:
        try:
            return self.stderr_path.read_text()[-4000:]
        except OSError:
            return ""

    # ----------------------------------------------------------------------------------------- bounded receiving
    def recv(self, type=None, timeout: float = 2.0, condition=None, max_messages: int = 200000):
        """First message of ``type`` (a name or a list) satisfying ``condition``, or None after ``timeout`` s."""
        types = None if type is None else ({type} if isinstance(type, str) else set(type))
        deadline = time.monotonic() + timeout
        for _ in range(max_messages):
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(blocking=True, timeout=min(left, 0.5))
            if m is None:
                continue
            self.history.append(m)
            if types is not None and m.get_type() not in types:
                continue
            if condition is not None and not condition(m):
                continue
            return m
        return None

    def collect(self, duration_s: float, types=None, max_messages: int = 200000) -> list:
        """Every message (of ``types``) received during ``duration_s`` of wall time."""
        out = []
        deadline = time.monotonic() + duration_s
        for _ in range(max_messages):
            left = deadline - time.monotonic()
            if left <= 0:
                break
            m = self.conn.recv_match(blocking=True, timeout=min(left, 0.2))
            if m is not None:
                self.history.append(m)
            if m is not None and (types is None or m.get_type() in types):
                out.append(m)
        return out

    def statustexts(self, contains: str = "", wait_s: float = 2.0) -> list[str]:
        """STATUSTEXT texts seen so far (by any helper) containing ``contains``; if none yet, wait up to ``wait_s``
        for one."""
        found = [m.text for m in list(self.history) if m.get_type() == "STATUSTEXT" and contains in m.text]
        if not found and wait_s > 0:
            m = self.recv("STATUSTEXT", wait_s, condition=lambda m: contains in m.text)
            found = [m.text] if m is not None else []
        return found

    def command(self, command: int, *params, target=(1, 1), timeout: float = 3.0):
        """COMMAND_LONG and its COMMAND_ACK (None if none came)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(target[0], target[1], command, 0, *p)
        return self.recv("COMMAND_ACK", timeout=timeout, condition=lambda m: m.command == command)

    def params(self, max_messages: int = 200, timeout: float = 3.0) -> dict:
        """The vehicle's parameters, name -> value, by PARAM_REQUEST_LIST (as far as they came: at most
        ``max_messages`` PARAM_VALUEs, each waited for ``timeout`` s)."""
        self.conn.mav.param_request_list_send(1, 1)
        found = {}
        for _ in range(max_messages):
            m = self.recv("PARAM_VALUE", timeout)
            if m is None:
                break
            found[m.param_id] = m.param_value
            if len(found) == m.param_count:
                break
        return found

    def set_mode_px4(self, main: int, sub: int = 0, timeout: float = 3.0):
        return self.command(176, 29, main, sub, timeout=timeout)  # pymavlink px4_map: base 29

    def frame(self, timeout: float = 2.0):
        """(ATTITUDE, LOCAL_POSITION_NED) of one lockstep answer: LOCAL_POSITION_NED closes the frame."""
        att = None
        deadline = time.monotonic() + timeout
        for _ in range(10000):
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            m = self.conn.recv_match(blocking=True, timeout=left)
            if m is None:
                return None
            t = m.get_type()
            if t == "ATTITUDE":
                att = m
            elif t == "LOCAL_POSITION_NED":
                if att is not None and m.time_boot_ms == att.time_boot_ms:
                    return att, m
            else:
                self.history.append(m)
        return None
