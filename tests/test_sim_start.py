"""``--sim``'s start-up: the built-in vehicle's compile is waited for (bounded by [service] sim_start_timeout_s),
not counted against the HEARTBEAT timeout, and the error names the real cause (it exited; it is still starting).
Ctrl-C in the start-up prints no traceback, and a start-up that flew nothing (Ctrl-C, a bad mission, a sim that
died) leaves no run folder."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from offboard.service.simproc import SimProcess, SimStartError
from service_procs import ROOT, free_port, wait_for

# a stand-in for simbridge: starts for START_S seconds (its "compile"), then says it is ready (argv[-1]) and serves
FAKE = """
import sys, time
start_s, code = float(sys.argv[1]), int(sys.argv[2])
time.sleep(start_s)
if code:
    sys.exit(code)
open(sys.argv[-1], "w").write("127.0.0.1:1\\n")
time.sleep(60)
"""


def _fake(start_s: float, code: int = 0) -> SimProcess:
    sim = SimProcess([], quiet=False)
    sim.cmd = [sys.executable, "-c", FAKE, str(start_s), str(code)]
    return sim


def test_a_slow_start_is_waited_for_and_said():
    said = []
    with _fake(1.5) as sim:
        import offboard.service.simproc as simproc

        every, simproc.SAY_EVERY_S = simproc.SAY_EVERY_S, 0.5
        try:
            waited = sim.wait_ready(60.0, lambda: False, said.append)
        finally:
            simproc.SAY_EVERY_S = every
        assert waited >= 1.5 and sim.ready
        assert said and all("still starting" in s for s in said)
    assert sim.proc is None and not sim.ready_file, "stopped, and its ready file's folder is gone"


def test_a_sim_that_dies_in_its_start_up_is_named():
    with _fake(0.2, code=3) as sim:
        with pytest.raises(SimStartError, match="exited during its start-up with code 3"):
            sim.wait_ready(60.0, lambda: False, print)


def test_a_sim_still_starting_at_the_bound_is_named():
    with _fake(30.0) as sim:
        with pytest.raises(SimStartError, match=r"still starting .*sim_start_timeout_s"):
            sim.wait_ready(0.5, lambda: False, print)


def test_ctrl_c_while_it_starts_ends_the_wait_and_the_child_without_a_traceback(capfd):
    sim = _fake(30.0)
    sim.cmd[2] = "import time; time.sleep(30)"  # a start-up that would take long (no handler of its own)
    with sim:
        child = sim.proc
        os.kill(child.pid, signal.SIGINT)  # what the terminal sends the whole group: ignored while it starts
        time.sleep(0.5)
        assert child.poll() is None
        with pytest.raises(KeyboardInterrupt):
            sim.wait_ready(60.0, lambda: True, print)
    assert child.returncode == -signal.SIGTERM, "ended by SIGTERM, not by the kill after it"
    assert "Traceback" not in capfd.readouterr().err


def _service(tmp_path, *extra, **popen):
    return subprocess.Popen([sys.executable, "-m", "offboard", "--sim", "--lockstep", "--udp", str(free_port()),
                             "--output", "torque", "--duration", "1", "--no-zenoh", "--out", str(tmp_path / "run"),
                             *extra], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), **popen)


def test_a_sim_that_cannot_start_is_the_error_and_leaves_no_run_folder(tmp_path):
    p = _service(tmp_path, "--sim-args=--rate NOSUCH=5")
    out, err = p.communicate(timeout=240)
    assert p.returncode == 2, err
    assert "exited during its start-up with code 2" in err and "no vehicle HEARTBEAT" not in err and "Traceback" not in err, err
    assert not (tmp_path / "run").exists()


def test_a_bad_mission_leaves_no_run_folder(tmp_path):
    p = _service(tmp_path, "--mission", "nosuch")
    out, err = p.communicate(timeout=240)
    assert p.returncode == 2 and "nosuch" in err, err
    assert not (tmp_path / "run").exists()


def test_ctrl_c_in_the_start_up_prints_no_traceback_and_leaves_no_run_folder(tmp_path):
    """Ctrl-C as a terminal sends it: SIGINT to the service's whole process group (its own, started here)."""
    p = _service(tmp_path, start_new_session=True)
    try:
        lines = []
        end = time.monotonic() + 120
        while time.monotonic() < end:  # until the built-in vehicle is starting
            line = p.stderr.readline()
            lines.append(line)
            if not line or "starting the built-in vehicle" in line:
                break
        time.sleep(0.5)
        os.killpg(p.pid, signal.SIGINT)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait(10)
    err = "".join(lines) + err
    assert p.returncode == 1, err
    assert "Traceback" not in err, err
    assert not (tmp_path / "run").exists()
