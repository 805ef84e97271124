"""``python -m offboard simulate`` as a user runs it: without --out each run gets its own new folder (printed), never
another run's."""

from __future__ import annotations

import os
import subprocess
import sys

from offboard.paths import new_run_dir
from service_procs import ROOT


def _simulate(cwd, *args):
    return subprocess.run([sys.executable, "-m", "offboard", "simulate", "--duration", "0.2", "--quiet", *args],
                          cwd=cwd, capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)))


def test_simulate_without_out_never_overwrites_another_run(tmp_path):
    folders = []
    for _ in range(2):
        p = _simulate(tmp_path)
        assert p.returncode == 0, p.stderr
        line = next(l for l in p.stdout.splitlines() if l.startswith("run folder: "))
        folders.append(line.split("run folder: ", 1)[1].split()[0])
    assert folders[0] != folders[1], folders
    for f in folders:
        assert (tmp_path / f / "summary.json").exists() and f.startswith("runs/ssnn-appc-")


def test_new_run_dirs_in_the_same_second_are_two(tmp_path):
    a, b, c = (new_run_dir(tmp_path, "x") for _ in range(3))
    assert len({a, b, c}) == 3 and all(p.is_dir() and not any(p.iterdir()) for p in (a, b, c))


def test_ctrl_c_in_the_start_up_prints_no_traceback_and_writes_no_folder(tmp_path):
    """Ctrl-C half a second in (the imports, or the kernels' load: no step is flown before it) ends the run with
    "aborted", exit status 130 (or, in the interpreter's own start, the signal's), and no run folder."""
    import signal
    import time

    p = subprocess.Popen([sys.executable, "-m", "offboard", "simulate", "--duration", "30"], cwd=tmp_path,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    assert p.returncode in (130, -signal.SIGINT), (p.returncode, err)
    assert "Traceback" not in err, err
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())
