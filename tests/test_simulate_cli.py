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
