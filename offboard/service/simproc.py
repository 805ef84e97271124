"""The built-in vehicle (``--sim``): simbridge in a child process, started once the service listens and ended
by its own PID (SIGTERM, then kill) when the service stops.

Its start-up compiles the plant's and the inner loops' kernels (seconds from numba's cache, a minute or more on a
fresh cache on a busy machine): the service waits for it to say it is ready (``--ready-file``) before the
HEARTBEAT timeout starts, and if it dies first the error says so. Until it is ready it ignores Ctrl-C (the
terminal sends it to the whole process group: the service alone decides) and is always ended with SIGTERM, so a
start-up cut short prints no traceback; numba writes each cache entry whole (a temporary file, then a rename) or not at
all, so an interrupted compile leaves the cache as it was."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

from ..mavlink.udp import free_port
from ..paths import PACKAGE_PARENT

__all__ = ["SimProcess", "SimStartError"]

SAY_EVERY_S = 15.0  # while the built-in vehicle starts, say so this often
# OURS: after SIGTERM, a lockstep simbridge first flies out the hold after a hand-over (at most its
# --after-handover-s of sim time, 20 s: a few seconds of CPU), then exits; kill it only after this long
STOP_WAIT_S = 30.0


class SimStartError(RuntimeError):
    """The built-in vehicle did not start: it exited, or was not ready in time (the message says which)."""




class SimProcess:
    """``python -m simbridge`` for one service run; a context manager that always ends the child it started."""

    def __init__(self, args: list[str], quiet: bool, address: tuple[str, int] | None = None):
        self.cmd = [sys.executable, "-m", "simbridge"] + [str(a) for a in args]
        self.quiet = quiet
        self.address = address  # where the sim sends from (its --bind), when this service chose it
        self.proc: subprocess.Popen | None = None
        self._dir: Path | None = None  # holds the ready file
        self.ready = False

    @classmethod
    def for_service(cls, opts, period_s: float, ending: Path | None = None, fast_step: bool = False,
                    spin_us: float = 0.0) -> "SimProcess":
        """The sim the options ask for: same port, config (with the same --set overrides) and key, lockstep at the
        control period; ``ending``: where it writes how the flight ended after a hand-over (its ``--ending``, issue
        21: the run folder's ``ending.json``), unless ``--sim-args`` names one; ``fast_step``: a setpoint buys
        ``period_s`` whatever the [noise] stream (simbridge ``--lockstep-fast-step``); ``spin_us``: its lockstep
        reads spin this long before they sleep (``[service] lockstep_cpu = "split"``; simbridge
        ``--lockstep-spin-us``)."""
        o = opts
        args = ["--udp", str(o.udp_port), "--config", str(o.config), "--personality", o.sim_personality]
        for text in o.overrides:
            args += ["--set", text]
        if o.lockstep:
            args += ["--lockstep", "--lockstep-period-ms", f"{period_s * 1000:g}"]
            if fast_step:  # the controller's own fast step: the estimate comes on its schedule inside it
                args += ["--lockstep-fast-step"]
            if spin_us > 0:
                args += ["--lockstep-spin-us", f"{spin_us:g}"]
        if o.signing_key:
            args += ["--signing-key", str(o.signing_key)]
        if o.signing_passphrase:
            args += ["--signing-passphrase", str(o.signing_passphrase)]
        if o.sysid:
            args += ["--sysid", str(o.sysid)]
        if ending is not None and not any(a == "--ending" or a.startswith("--ending=") for a in o.sim_args):
            args += ["--ending", str(ending)]
        address = None
        if "--bind" not in o.sim_args and not any(a.startswith("--bind=") for a in o.sim_args):
            # its own port, chosen here, so that discovery pins it: nothing else on ours is even asked
            address = ("127.0.0.1", free_port())
            args += ["--bind", f"{address[0]}:{address[1]}"]
        return cls(args + list(o.sim_args), o.quiet, address)

    def describe(self) -> str:
        return " ".join(self.cmd[1:])

    @property
    def ready_file(self) -> Path | None:
        return None if self._dir is None else self._dir / "ready"

    def start(self) -> None:
        # the child imports the same simbridge as this process, wherever it is installed or checked out
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (str(PACKAGE_PARENT),
                                                                       os.environ.get("PYTHONPATH")))))
        self._dir = Path(tempfile.mkdtemp(prefix="offboard-sim-"))
        self.ready = False
        # SIGINT ignored from the start (an ignored signal stays ignored across exec, and Python then installs no
        # KeyboardInterrupt for it); simbridge takes SIGINT again once it serves
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            self.proc = subprocess.Popen(self.cmd + ["--ready-file", str(self.ready_file)], env=env,
                                         stdout=subprocess.DEVNULL,
                                         stderr=None if not self.quiet else subprocess.DEVNULL)
        finally:
            signal.signal(signal.SIGINT, old)

    def wait_ready(self, timeout_s: float, stop: Callable[[], bool], say: Callable[[str], None],
                   poll_s: float = 0.05) -> float:
        """Wait (at most ``timeout_s``) until the child says it is ready; the seconds waited. SimStartError if it
        exits first or is still starting at the end; KeyboardInterrupt if ``stop()`` becomes true."""
        t0 = time.monotonic()
        next_say = SAY_EVERY_S
        while True:
            if self.ready_file.exists():
                self.ready = True
                return time.monotonic() - t0
            code = self.proc.poll()
            if code is not None:
                raise SimStartError(f"the built-in vehicle (simbridge) exited during its start-up with code {code}"
                                    + ("" if self.quiet else " (its error is above)") + f": {self.describe()}")
            waited = time.monotonic() - t0
            if waited >= timeout_s:
                raise SimStartError(f"the built-in vehicle (simbridge) was still starting (compiling its kernels) "
                                    f"after {waited:.0f} s ([service] sim_start_timeout_s); on a busy machine a "
                                    "first run compiles slowly: run again (what was compiled is cached) or raise "
                                    "it")
            if stop():
                raise KeyboardInterrupt
            if waited >= next_say:
                say(f"the built-in vehicle is still starting (compiling its kernels: a first run only) ... "
                    f"{waited:.0f} s of at most {timeout_s:g} s")
                next_say += SAY_EVERY_S
            time.sleep(poll_s)

    def stop(self) -> None:
        p, self.proc = self.proc, None
        try:
            if p is None or p.poll() is not None:
                return
            # SIGTERM: serving, simbridge's clean stop (its counters line); still starting, an end without a traceback
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=STOP_WAIT_S)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=5)
        finally:
            if self._dir is not None:
                shutil.rmtree(self._dir, ignore_errors=True)
                self._dir = None

    def __enter__(self) -> "SimProcess":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
