"""Process helpers for the full-loop tests: free loopback ports, a Zenoh router in the test, and the service run as
a user runs it (``python -m offboard ...``), ended by its own PID. Every wait here is bounded."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from simbridge.testing import free_port  # noqa: F401  (the one free-port helper, for the tests that import it from here)

ROOT = Path(__file__).resolve().parents[1]




def zenoh_client_config(tmp: Path, tcp_port: int) -> Path:
    p = tmp / "zenoh-client.json5"
    p.write_text(json.dumps({"mode": "client", "connect": {"endpoints": [f"tcp/127.0.0.1:{tcp_port}"]},
                             "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
    return p


class ZenohCollector:
    """A router session in the test (loopback, no scouting) that records every sample under ``prefix/**``."""

    def __init__(self, tcp_port: int, prefix: str = "ssnn_appc", limit: int = 200_000):
        import zenoh

        cfg = zenoh.Config.from_json5(json.dumps({
            "mode": "router", "listen": {"endpoints": [f"tcp/127.0.0.1:{tcp_port}"]},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}, "delay": 0}}))
        self.session = zenoh.open(cfg)
        self.samples: list[tuple[str, dict]] = []
        self.alive: list[tuple[str, str]] = []
        self.lock = threading.Lock()
        self.limit = limit
        self.sub = self.session.declare_subscriber(f"{prefix}/**", self._on)
        self.live = self.session.liveliness().declare_subscriber(f"{prefix}/*/alive", self._on_live, history=True)

    def _on(self, sample) -> None:
        with self.lock:
            if len(self.samples) < self.limit:
                self.samples.append((str(sample.key_expr), json.loads(sample.payload.to_bytes())))

    def _on_live(self, sample) -> None:
        with self.lock:
            self.alive.append((str(sample.key_expr), str(sample.kind)))

    def last(self, key_suffix: str):
        with self.lock:
            for k, v in reversed(self.samples):
                if k.endswith(key_suffix):
                    return k, v
        return None, None

    def close(self) -> None:
        self.sub.undeclare()
        self.live.undeclare()
        self.session.close()


class Proc:
    """``python -m <module> args`` in the repo, output to files, ended by PID on exit (SIGINT, then kill)."""

    def __init__(self, module: str, args: list[str], log_dir: Path, name: str, timeout_s: float = 300.0):
        self.cmd = [sys.executable, "-m", module] + [str(a) for a in args]
        self.out_path, self.err_path = log_dir / f"{name}.out", log_dir / f"{name}.err"
        self.timeout_s = timeout_s
        self.proc: subprocess.Popen | None = None

    def __enter__(self) -> "Proc":
        env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        self._out, self._err = open(self.out_path, "w"), open(self.err_path, "w")
        self.proc = subprocess.Popen(self.cmd, cwd=ROOT, stdout=self._out, stderr=self._err, env=env)
        return self

    def wait(self, timeout_s: float | None = None) -> int:
        return self.proc.wait(timeout=timeout_s or self.timeout_s)

    def interrupt(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()

    def __exit__(self, *exc) -> None:
        p = self.proc
        if p is not None and p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
        self._out.close()
        self._err.close()

    @property
    def stdout(self) -> str:
        return self.out_path.read_text()

    @property
    def stderr(self) -> str:
        return self.err_path.read_text()


def wait_for(pred, timeout_s: float, step_s: float = 0.05) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step_s)
    return pred()


def fly_through_relay(tmp: Path, relay, sim_args: list, args: list, *, entered: tuple[str, ...], attack=None,
                      wait_s: float = 90.0, timeout_s: float = 200.0, join_s: float = 10.0) -> tuple[int, dict, str]:
    """simbridge and the service (``args``; its run folder ``tmp / "run"``) flown through an on-path ``relay``
    (started by the caller, stopped here), both ended by their own PIDs. ``attack(relay, svc)`` runs in a thread once
    the service has said one of ``entered`` (within ``wait_s``) and must return by itself. Returns (the service's exit
    code, its summary.json, its stderr)."""
    try:
        with Proc("simbridge", sim_args, tmp, "sim") as sim:
            with Proc("offboard", args, tmp, "service", timeout_s=timeout_s) as svc:
                t = None
                if attack is not None and wait_for(
                        lambda: any(e in svc.stderr for e in entered) or svc.proc.poll() is not None, wait_s):
                    t = threading.Thread(target=attack, args=(relay, svc), daemon=True)
                    t.start()
                code = svc.wait()
                if t is not None:
                    t.join(join_s)
            sim.interrupt()
            # (after the stop simbridge flies the hand-over's hold out, 20 s of its time, before it writes --truth:
            # on a loaded 2-CPU machine that took longer than 30 s of wall time)
            sim.wait(180)
    finally:
        relay.stop()
    path = tmp / "run" / "summary.json"
    assert path.exists(), svc.stderr[-3000:]
    return code, json.loads(path.read_text()), svc.stderr
