"""The real autopilots as test fixtures (issue 22; docs/design.md §10 "Real firmware as a test fixture").

Finds the SITL builds, starts one on free loopback ports in a fresh temporary working folder, waits until the
vehicle says its estimator is ready, and ends it by its PID. Nothing is copied into the repository (ArduPilot is
GPLv3) and nothing is written beside the binaries (that folder is read-only in CI).

Where they are looked for, first hit wins:

* ArduCopter: ``$ARDUPILOT_SITL`` (the ``arducopter`` binary, or its folder), else ``<repo>/../shared/sitl/arducopter/``;
  the defaults file is ``copter.parm`` beside the binary (``$ARDUPILOT_SITL_DEFAULTS`` to give another).
* PX4 (SIH): ``$PX4_SITL`` (the folder of ``run_sih.sh``, ``bin/px4`` and ``etc/``, or the script itself), else
  ``<repo>/../shared/sitl/px4/``.

Absent (or not runnable): :func:`find_arducopter` / :func:`find_px4` say why, and the tests skip with that reason.

Network (docs/design.md §9): both send MAVLink only to 127.0.0.1, but neither can be kept entirely off other addresses.
ArduCopter opens a receive-only RC-input socket on UDP 0.0.0.0:5501 (+10 per instance; it sends nothing, and it
cannot be turned off without patching the source); its TCP servers on 5762/5763 are turned off here
(``--serial1 none --serial2 none``). PX4 binds its UDP listening ports (14580+i, 18570+i, ...) on 0.0.0.0 and sends
only to 127.0.0.1. An instance is chosen whose ports are free, so two runs on one machine do not collide.

Time: both run on the wall clock scaled by a speed-up (``--speedup N`` / ``PX4_SIM_SPEED_FACTOR``); the vehicle's
``time_boot_ms`` is its own (scaled) time. The test service runs in real time on that clock.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from simbridge.testing import free_udp_port  # noqa: F401 (also used as sitl.free_udp_port)
from sitl_truth import judge_by_truth, read_truth  # noqa: F401 (the judge: sitl.judge_by_truth)

ROOT = Path(__file__).resolve().parents[1]
SHARED_SITL = ROOT.parent / "shared" / "sitl"
HOME = "-35.363261,149.165230,584,353"  # ArduPilot's CMAC test field, as sim_vehicle.py and fly_test.py use
STOP_WAIT_S = 10.0  # after SIGINT / SIGTERM, this long before SIGKILL
# the simulator's own truth, streamed beside the estimate (asked at the start; it persists): ArduPilot SITL's SIM_STATE
# (108, with lat_int / lon_int in degE7), PX4's ground truth HIL_STATE_QUATERNION (115). Flights are judged by it.
TRUTH_IDS = {"arducopter": 108, "px4": 115}
TRUTH_RATE_HZ = 50.0


@dataclass
class Found:
    """Where a SITL is, or why there is none (``why`` set, the paths None)."""

    kind: str  # "arducopter" or "px4"
    program: Path | None = None  # the arducopter binary / run_sih.sh
    defaults: Path | None = None  # copter.parm (ArduCopter only)
    why: str = ""
    where: str = ""  # how it was found (for messages)


def _executable(p: Path) -> bool:
    return p.is_file() and os.access(p, os.X_OK)


def find_arducopter() -> Found:
    env = os.environ.get("ARDUPILOT_SITL")
    where = f"ARDUPILOT_SITL={env}" if env else str(SHARED_SITL / "arducopter")
    base = Path(env) if env else SHARED_SITL / "arducopter"
    binary = base / "arducopter" if base.is_dir() else base
    if not _executable(binary):
        return Found("arducopter", why=f"no ArduCopter SITL binary at {binary} (set ARDUPILOT_SITL to the arducopter "
                                       "binary or its folder)", where=where)
    defaults = Path(os.environ.get("ARDUPILOT_SITL_DEFAULTS") or binary.parent / "copter.parm")
    if not defaults.is_file():
        return Found("arducopter", why=f"no defaults file {defaults} beside the ArduCopter SITL "
                                       "(set ARDUPILOT_SITL_DEFAULTS)", where=where)
    return Found("arducopter", binary, defaults, where=where)


def find_px4() -> Found:
    env = os.environ.get("PX4_SITL")
    where = f"PX4_SITL={env}" if env else str(SHARED_SITL / "px4")
    base = Path(env) if env else SHARED_SITL / "px4"
    if not base.exists():
        return Found("px4", why=f"no PX4 SITL (SIH) at {base} (set PX4_SITL to the folder of run_sih.sh)", where=where)
    script = base / "run_sih.sh" if base.is_dir() else base
    folder = script.parent
    for need in (script, folder / "bin" / "px4"):
        if not _executable(need):
            return Found("px4", why=f"no PX4 SITL (SIH) at {folder}: {need.name} missing or not executable (set "
                                    "PX4_SITL to the folder of run_sih.sh)", where=where)
    if not (folder / "etc").is_dir():
        return Found("px4", why=f"no etc/ in {folder}", where=where)
    return Found("px4", script, where=where)


def udp_free(port: int) -> bool:
    """Nothing holds UDP ``port`` on loopback (a socket bound to 0.0.0.0 on it counts)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        s.close()


def _instance(ports_of, limit: int, first: int = 0) -> int:
    for i in range(first, limit):
        if all(udp_free(p) for p in ports_of(i)):
            return i
    raise RuntimeError(f"no free SITL instance among 0..{limit - 1} (their UDP ports are in use)")


@dataclass
class Sitl:
    """One running SITL: its process (ended by :meth:`stop`, by PID), its folder, where the vehicle sends."""

    kind: str
    port: int  # UDP 127.0.0.1:port: the vehicle sends its MAVLink here (the service listens with --udp port)
    speedup: float
    cmd: list[str]
    env: dict
    workdir: Path
    instance: int = 0
    proc: subprocess.Popen | None = None
    started_s: float = 0.0
    log_path: Path = field(default=None)
    mocap: object = None  # a tests/sitl_mocap.py MocapRelay, started and stopped with the vehicle (PX4 only)

    def start(self) -> "Sitl":
        self.log_path = self.workdir / "sitl.out"
        self._log = open(self.log_path, "w")
        self.started_s = time.monotonic()
        # a session of its own: whatever it starts (PX4's module clients, its rcS shell) is in its process group
        self.proc = subprocess.Popen(self.cmd, cwd=self.workdir, env=self.env, stdout=self._log,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        if self.mocap is not None:
            self.mocap.start()
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> int | None:
        """SIGINT (ArduCopter) / SIGTERM (PX4), then SIGKILL after STOP_WAIT_S; then anything left in its process
        group (which it leads: the group's id is its PID). Its working folder is removed. The exit code."""
        if self.mocap is not None:
            self.mocap.stop()
        p = self.proc
        if p is not None:
            if p.poll() is None:
                p.send_signal(signal.SIGINT if self.kind == "arducopter" else signal.SIGTERM)
                try:
                    p.wait(timeout=STOP_WAIT_S)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=STOP_WAIT_S)
            try:
                os.killpg(p.pid, signal.SIGKILL)  # (its own group only; normally empty by now)
            except (ProcessLookupError, PermissionError):
                pass
            self._log.close()
        shutil.rmtree(self.workdir, ignore_errors=True)
        return None if p is None else p.returncode

    def log_tail(self, lines: int = 20) -> str:
        try:
            return "".join(self.log_path.read_text(errors="replace").splitlines(keepends=True)[-lines:])
        except (OSError, TypeError):
            return ""


def arducopter(found: Found, speedup: float = 1.0, port: int | None = None, extra: tuple = (),
               home: str = HOME, first_instance: int | None = None) -> Sitl:
    """ArduCopter ``--model quad`` (the README's command), not started. Instance: the first from
    ``first_instance`` (default :func:`instance_from`) whose RC-input port (5501 + 10 i) is free; it sends
    MAVLink 2 to udp 127.0.0.1:``port`` (``--serial0 udpclient``)."""
    port = port or free_udp_port()
    inst = _instance(lambda i: (5501 + 10 * i,), 16, instance_from(first_instance))
    work = Path(tempfile.mkdtemp(prefix="sitl-arducopter-"))
    cmd = [str(found.program), "--model", "quad", "--speedup", f"{speedup:g}", "--defaults", str(found.defaults),
           f"-I{inst}", "-w", "--home", home, "--serial0", f"udpclient:127.0.0.1:{port}",
           "--serial1", "none", "--serial2", "none", *extra]
    return Sitl("arducopter", port, speedup, cmd, dict(os.environ), work, inst)


def instance_from(first: int | None = None) -> int:
    """The first SITL instance to try: ``first`` if given, else ``$SITL_INSTANCE`` (so that runs sharing a machine
    keep to their own instances), else 0; later ones are tried while an instance's ports are taken."""
    if first is not None:
        return first
    raw = os.environ.get("SITL_INSTANCE", "")
    return int(raw) if raw.isdigit() and int(raw) < 16 else 0


def speedup(default: float) -> float:
    """The tests' speed-up: ``$SITL_SPEEDUP`` if set, else ``default``. At 5 the service's loop must keep up with
    five times the vehicle's stream; where the machine starves it, tests/sitl_verdict.py flies again at 1."""
    raw = os.environ.get("SITL_SPEEDUP", "")
    try:
        value = float(raw) if raw else default
    except ValueError:
        value = default
    return value if 0.0 < value <= 20.0 else default


def px4_speedup(wanted: float) -> float:
    """PX4's start script needs ``bc`` for a speed factor: ``wanted`` where bc is installed, else 1 (real time)."""
    return wanted if shutil.which("bc") is not None else 1.0


def px4(found: Found, speedup: float = 1.0, first_instance: int | None = None, mocap: bool = False,
        mocap_seed: int = 0) -> Sitl:
    """PX4 SIH quad through ``run_sih.sh`` (PX4_WORKDIR a fresh folder, PX4_INSTANCE the first whose ports are
    free, from ``first_instance``: default :func:`instance_from`), not started. It sends its offboard
    (onboard-mode) link to 127.0.0.1:14540+i. ``mocap``: EKF2 on a motion-capture pose instead of SIH's GPS
    (tests/sitl_mocap.py: its parameters at boot, its relay started and stopped with the vehicle)."""
    inst = _instance(lambda i: (14540 + i, 14580 + i, 18570 + i, 14280 + i, 13030 + i, 19450 + i, 19410 + i), 16,
                     instance_from(first_instance))
    work = Path(tempfile.mkdtemp(prefix="sitl-px4-"))  # (not "px4_*": PX4 keeps its own /tmp/px4_lock-i)
    env = dict(os.environ, PX4_WORKDIR=str(work), PX4_INSTANCE=str(inst))
    if speedup != 1.0:
        env["PX4_SIM_SPEED_FACTOR"] = f"{speedup:g}"
    v = Sitl("px4", 14540 + inst, speedup, [str(found.program)], env, work, inst)
    if mocap:
        import sitl_mocap

        v.env = sitl_mocap.boot_env(v.env)
        try:
            v.mocap = sitl_mocap.MocapRelay(inst, work, seed=mocap_seed)
        except OSError:  # (its port taken since the instance was chosen)
            shutil.rmtree(work, ignore_errors=True)
            raise
    return v


@dataclass
class Ready:
    """What :func:`start_ready` saw: wall seconds from the start to the first HEARTBEAT and to readiness, the
    vehicle's own clock at readiness, the estimator flags then, and every STATUSTEXT (in order)."""

    heartbeat_s: float = 0.0
    ready_s: float = 0.0
    ready_boot_s: float = 0.0
    flags: int | None = None
    texts: list = field(default_factory=list)
    autopilot: int = 0


def start_ready(sitl: Sitl, timeout_s: float, params: dict | None = None) -> Ready:
    """Start ``sitl`` and wait (at most ``timeout_s`` of wall time) until it says its estimator is ready: listening
    where it sends (pymavlink ``udpin:127.0.0.1:port``, bound before the start so nothing is lost), asking
    ArduCopter for EKF_STATUS_REPORT, LOCAL_POSITION_NED and SYS_STATUS (it streams nothing unasked), and judging
    by :func:`offboard.service.readiness.estimator_missing` plus LOCAL_POSITION_NED arriving. ``params`` are set
    (PARAM_SET, float) after the first HEARTBEAT. The socket is closed on return: the service takes the port.
    RuntimeError (with the log's tail) if the vehicle exits or is not ready in time."""
    from offboard.mavlink.protocol import M  # (MAVLink 2 before pymavlink.mavutil)
    from offboard.service.readiness import estimator_missing
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{sitl.port}", source_system=250, source_component=190,
                                      dialect="ardupilotmega")
    out = Ready()
    try:
        sitl.start()
        deadline = sitl.started_s + timeout_s
        hb = lpos = None
        kind = "ardupilot" if sitl.kind == "arducopter" else "px4"
        while True:
            now = time.monotonic()
            if now > deadline or not sitl.alive():
                what = "exited" if not sitl.alive() else f"not ready after {timeout_s:g} s"
                raise RuntimeError(f"{sitl.kind} SITL {what} (flags {out.flags}, LOCAL_POSITION_NED "
                                   f"{'seen' if lpos else 'never'}); its log:\n{sitl.log_tail()}")
            msg = conn.recv_match(blocking=True, timeout=0.1)
            if msg is None:
                continue
            t = msg.get_type()
            if t == "HEARTBEAT" and hb is None and msg.get_srcComponent() == 1:
                hb, out.heartbeat_s, out.autopilot = msg, now - sitl.started_s, msg.autopilot
                _on_first_heartbeat(conn, msg, sitl.kind, params or {}, M)
            elif t == "STATUSTEXT":
                out.texts.append(msg.text)
            elif t in ("EKF_STATUS_REPORT", "ESTIMATOR_STATUS"):
                out.flags = int(msg.flags)
            elif t == "LOCAL_POSITION_NED":
                lpos = msg
            if lpos is not None and out.flags is not None and not estimator_missing(out.flags, kind):
                out.ready_s, out.ready_boot_s = now - sitl.started_s, lpos.time_boot_ms / 1000.0
                return out
    finally:
        conn.close()


def _on_first_heartbeat(conn, hb, kind: str, params: dict, M) -> None:
    sysid = hb.get_srcSystem()
    asks = [(TRUTH_IDS[kind], TRUTH_RATE_HZ)]
    if kind == "arducopter":  # streams it sends only on request
        asks += [(M.MAVLINK_MSG_ID_EKF_STATUS_REPORT, 5.0), (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 5.0),
                 (M.MAVLINK_MSG_ID_SYS_STATUS, 5.0)]
    for mid, hz in asks:  # (intervals persist on the vehicle: the service's tlog then holds the truth too)
        conn.mav.command_long_send(sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 1e6 / hz, 0, 0, 0, 0, 0)
    for name, value in params.items():
        conn.mav.param_set_send(sysid, 1, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32)
