"""The built-in vehicle (``--sim``): simbridge in a child process, started once the service listens and ended
by its own PID (SIGINT, then kill) when the service stops."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys

from ..paths import PACKAGE_PARENT

__all__ = ["SimProcess"]


def _free_udp_port() -> int:
    """A loopback UDP port that was free a moment ago (the sim binds it at once)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class SimProcess:
    """``python -m simbridge`` for one service run; a context manager that always ends the child it started."""

    def __init__(self, args: list[str], quiet: bool, address: tuple[str, int] | None = None):
        self.cmd = [sys.executable, "-m", "simbridge"] + [str(a) for a in args]
        self.quiet = quiet
        self.address = address  # where the sim sends from (its --bind), when this service chose it
        self.proc: subprocess.Popen | None = None

    @classmethod
    def for_service(cls, opts, period_s: float) -> "SimProcess":
        """The sim the options ask for: same port, config (with the same --set overrides) and key, lockstep at the
        control period."""
        o = opts
        args = ["--udp", str(o.udp_port), "--config", str(o.config), "--personality", o.sim_personality]
        for text in o.overrides:
            args += ["--set", text]
        if o.lockstep:
            args += ["--lockstep", "--lockstep-period-ms", f"{period_s * 1000:g}"]
        if o.signing_key:
            args += ["--signing-key", str(o.signing_key)]
        if o.signing_passphrase:
            args += ["--signing-passphrase", str(o.signing_passphrase)]
        if o.sysid:
            args += ["--sysid", str(o.sysid)]
        address = None
        if "--bind" not in o.sim_args and not any(a.startswith("--bind=") for a in o.sim_args):
            # its own port, chosen here, so that discovery pins it (issue 23): nothing else on ours is even asked
            address = ("127.0.0.1", _free_udp_port())
            args += ["--bind", f"{address[0]}:{address[1]}"]
        return cls(args + list(o.sim_args), o.quiet, address)

    def describe(self) -> str:
        return " ".join(self.cmd[1:])

    def start(self) -> None:
        # the child imports the same simbridge as this process, wherever it is installed or checked out
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (str(PACKAGE_PARENT),
                                                                       os.environ.get("PYTHONPATH")))))
        self.proc = subprocess.Popen(self.cmd, env=env, stdout=subprocess.DEVNULL,
                                     stderr=None if not self.quiet else subprocess.DEVNULL)

    def stop(self) -> None:
        p, self.proc = self.proc, None
        if p is None or p.poll() is not None:
            return
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)

    def __enter__(self) -> "SimProcess":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
