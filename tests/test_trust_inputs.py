"""Local inputs that a hostile or careless hand can give (issue 23, items 4 and 7), each to a real process: mission
files with numbers no plan can hold, and signing key files that are not keys. Each was a traceback or was taken
silently at 2e0221c; each must now be one line that says what is wrong (or, for a key others can read, a warning).
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from service_procs import ROOT, free_port


def _run(module: str, args, timeout_s: float = 90.0) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", module, *[str(a) for a in args]], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout_s, env=env)


def _one_line_error(out: subprocess.CompletedProcess, *words: str) -> str:
    lines = [line for line in out.stderr.strip().splitlines() if line.strip()]
    assert out.returncode == 2, (out.returncode, out.stderr[-2000:])
    assert "Traceback" not in out.stderr and len(lines) == 1 and "error" in lines[0], out.stderr[-3000:]
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


# ------------------------------------------------------------------------------------------------- mission files
BAD_MISSIONS = {
    "goto-1e308": ('[[segment]]\nkind = "goto"\nposition_m = [1e308, 1e308, 1e308]\n', "position_m"),
    "goto-1e200": ('[[segment]]\nkind = "goto"\nposition_m = [1e200, 0.0, 2.0]\n', "position_m"),
    "takeoff-1e308": ('[[segment]]\nkind = "takeoff"\naltitude_m = 1e308\n', "altitude_m"),
    "paper-1e308": ('[[segment]]\nkind = "paper"\nduration_s = 1e308\n', "duration_s"),
    "circle-turns": ('[[segment]]\nkind = "circle"\ncentre_m = [0.0, 0.0, 2.0]\nradius_m = 2.0\nspeed_m_s = 1.0\n'
                     'turns = 1e308\n', "turns"),
    "figure8-huge": ('[[segment]]\nkind = "figure8"\ncentre_m = [0.0, 0.0, 2.0]\nhalf_length_m = 1e308\n'
                     'half_width_m = 2.0\nspeed_m_s = 1.0\n', "half_length_m"),
    "tiny-speed": ('[mission]\nmax_speed_m_s = 1e-300\nmax_accel_m_s2 = 1e-300\n[[segment]]\nkind = "goto"\n'
                   'position_m = [1.0, 1.0, 1.0]\n', "max_speed_m_s"),
}


@pytest.mark.parametrize("name", sorted(BAD_MISSIONS))
def test_a_mission_file_with_unflyable_numbers_is_a_one_line_error(tmp_path, name):
    """2e0221c: goto [1e308, 1e308, 1e308] in a mission file was a traceback (OverflowError at
    offboard/mission/limits.py:116), and so was every other number whose plan overflowed (1e308 m up, a 1e308 s
    segment, 1e308 turns, a speed limit of 1e-300). Now each is refused as the file is read, naming the key."""
    text, key = BAD_MISSIONS[name]
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    out = _run("offboard", ["simulate", "--mission", path, "--duration", 1, "--out", tmp_path / "run", "--quiet"])
    _one_line_error(out, key, name)


def test_the_service_refuses_such_a_mission_before_it_touches_a_vehicle(tmp_path):
    path = tmp_path / "far.toml"
    path.write_text(BAD_MISSIONS["goto-1e308"][0])
    out = _run("offboard", ["--udp", free_port(), "--mission", path, "--no-zenoh", "--out", tmp_path / "run",
                            "--set", "service.connect_timeout_s=3"])
    _one_line_error(out, "position_m", "the vehicle was not touched")
