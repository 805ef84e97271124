"""A plain (non-editable) install works away from the checkout: the configs ship as package data."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(cmd, cwd, env=None, timeout=600):
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd}: {proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return proc


def test_a_built_wheel_simulates_from_another_directory(tmp_path):
    wheels, site, elsewhere = tmp_path / "wheels", tmp_path / "site", tmp_path / "elsewhere"
    elsewhere.mkdir()
    # the wheel pip builds for `pip install .`; its dependencies are this environment's (--no-deps)
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", wheels, ROOT],
         cwd=tmp_path)
    wheel = next(wheels.glob("*.whl"))
    _run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", site, wheel], cwd=tmp_path)
    assert (site / "offboard" / "configs" / "paper.toml").is_file()
    assert (site / "offboard" / "configs" / "zenoh.json5").is_file()
    assert (site / "offboard" / "configs" / "airframes" / "x500.toml").is_file()  # extends ../paper.toml there
    assert (site / "offboard" / "configs" / "noise" / "realistic.toml").is_file()  # the airframes' [noise] profile
    env = dict(os.environ, PYTHONPATH=str(site))
    where = _run([sys.executable, "-c", "import offboard, simbridge; print(offboard.__file__); "
                  "print(simbridge.__file__)"], cwd=elsewhere, env=env).stdout.split()
    assert all(Path(p).is_relative_to(site) for p in where), where
    _run([sys.executable, "-m", "offboard", "simulate", "--duration", "2", "--out", "run", "--quiet"], cwd=elsewhere,
         env=env)
    summary = json.loads((elsewhere / "run" / "summary.json").read_text())
    assert summary["ran_to_end"] and not summary["nonfinite"]
    assert summary["config"].endswith("paper.toml") and Path(summary["config"]).is_relative_to(site)
    # an airframe file: its [noise] profile = "realistic" is read from the installed package, not the checkout
    _run([sys.executable, "-m", "offboard", "simulate", "--duration", "2", "--out", "x500", "--quiet", "--config",
          site / "offboard" / "configs" / "airframes" / "x500.toml"], cwd=elsewhere, env=env)
    x500 = json.loads((elsewhere / "x500" / "config.json").read_text())
    assert x500["noise"]["profile"] == "realistic" and x500["noise"]["state_rate_hz"] == 200.0
    help_text = _run([sys.executable, "-m", "simbridge", "--help"], cwd=elsewhere, env=env).stdout
    assert "paper.toml" in help_text
