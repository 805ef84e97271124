"""Local inputs that a hostile or careless hand can give (issue 23, items 4 and 7), each to a real process: mission
files with numbers no plan can hold, and signing key files that are not keys. Each was a traceback or was taken
silently at 2e0221c; each must now be one line that says what is wrong (or, for a key others can read, a warning).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from service_procs import ROOT, Proc, free_port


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


# ------------------------------------------------------------------------------------------------------ key files
WEAK_KEYS = {
    "1-byte": b"k",
    "31-bytes": bytes(range(1, 32)),
    "33-bytes": bytes(range(1, 34)),
    "63-hex": b"ab" * 31 + b"c\n",
    "65-hex": b"ab" * 32 + b"c\n",
    "32-nul": bytes(32),
    "64-hex-zeros": b"0" * 64 + b"\n",
    "20-mb": bytes(range(256)) * (20 * 4096),
}


def _key(tmp_path, name: str, data: bytes, mode: int = 0o600):
    path = tmp_path / name
    path.write_bytes(data)
    path.chmod(mode)
    return path


@pytest.mark.parametrize("name", sorted(WEAK_KEYS))
def test_a_key_file_that_is_not_a_key_is_refused_by_the_service(tmp_path, name):
    """2e0221c took every one of these (as a raw key or as a passphrase) and went on to wait for a vehicle. Now a key
    file is exactly 32 raw bytes or 64 hex digits, not one repeated byte; anything else is one line, at once."""
    key = _key(tmp_path, name, WEAK_KEYS[name])
    out = _run("offboard", ["--udp", free_port(), "--signing-key", key, "--no-zenoh", "--out", tmp_path / "run",
                            "--set", "service.connect_timeout_s=2"])
    _one_line_error(out, "--signing-key", str(key))
    assert not (tmp_path / "run" / "summary.json").exists()


@pytest.mark.parametrize("name", ["1-byte", "33-bytes", "65-hex", "32-nul", "20-mb"])
def test_a_key_file_that_is_not_a_key_is_refused_by_simbridge(tmp_path, name):
    key = _key(tmp_path, name, WEAK_KEYS[name])
    out = _run("simbridge", ["--udp", free_port(), "--signing-key", key, "--timeout", 3])
    _one_line_error(out, str(key))


def test_a_key_file_others_can_read_is_taken_with_a_warning(tmp_path):
    """2e0221c said nothing about a key file every user of the machine can read. Now both ends warn (and still
    run); a key only its owner reads gets no warning."""
    key = bytes.fromhex("5d" * 8 + "a1" * 8 + "07" * 8 + "e4" * 8)
    shared = _key(tmp_path, "shared.key", key, 0o644)
    private = _key(tmp_path, "private.key", key, 0o600)
    warned = _run("simbridge", ["--udp", free_port(), "--signing-key", shared, "--duration", 0.2, "--timeout", 10])
    quiet = _run("simbridge", ["--udp", free_port(), "--signing-key", private, "--duration", 0.2, "--timeout", 10])
    assert warned.returncode == 0 and quiet.returncode == 0, warned.stderr + quiet.stderr
    assert "warning" in warned.stderr and "readable by other users" in warned.stderr and "0644" in warned.stderr
    assert "warning" not in quiet.stderr, quiet.stderr
    svc = _run("offboard", ["--udp", free_port(), "--signing-key", shared, "--no-zenoh", "--out", tmp_path / "run",
                            "--set", "service.connect_timeout_s=1"])
    assert svc.stderr.splitlines()[0].startswith("warning: --signing-key") and "chmod 600" in svc.stderr


def test_a_passphrase_is_an_explicit_option_and_flies(tmp_path):
    """The passphrase of MAVProxy's signing setup is still there, but only when asked for (--signing-passphrase):
    too short is refused; a good one signs a lockstep flight with the built-in vehicle, which gets the same."""
    short = _key(tmp_path, "short.txt", b"seven77\n")
    out = _run("offboard", ["--udp", free_port(), "--signing-passphrase", short, "--no-zenoh", "--out",
                            tmp_path / "no"])
    _one_line_error(out, "--signing-passphrase", "at least 8")
    good = _key(tmp_path, "pass.txt", b"correct horse battery staple\n")
    args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--duration", 2, "--no-zenoh",
            "--signing-passphrase", good, "--out", tmp_path / "run"]
    with Proc("offboard", args, tmp_path, "service", timeout_s=200) as svc:
        code = svc.wait()
    assert code == 0, svc.stderr[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["ran_to_end"] and s["sim_s"] >= 1.99 and s["unsigned_rejected"] == 0
    assert "--signing-passphrase" in (tmp_path / "service.err").read_text()  # passed on to the built-in vehicle
