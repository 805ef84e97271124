"""Bad local input to the service (issue 10): each case is one line on stderr that says what is wrong, and a non-zero
exit; never a traceback, never a wait for a vehicle that cannot come."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from conftest import ROOT
from service_procs import free_port


def _run(args, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "offboard", "--quiet", "--no-zenoh", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout_s)


def _assert_one_line_error(proc, *words):
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert proc.returncode != 0, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.mark.parametrize("override, words", [
    ("model.thrust_max_N=inf", ("thrust_max_N", "finite")),
    ("model.mass_kg=nan", ("mass_kg", "finite")),
    ("plant.mass_kg=-2.0", ("[plant] mass",)),
    ("controller.kp1=[nan, 0.15, 0.15]", ("kp1", "finite")),
    ("controller.kp1=[-0.15, 0.15, 0.15]", ("kp1", "> 0")),
    ("ssnn.kw1=-300.0", ("kw1", "> 0")),
    ("scenario.initial_position_m=[nan, 1.0, 0.0]", ("initial_position_m", "finite")),
    ("scenario.duration_s=-5.0", ("duration_s", "> 0")),
    ("service.connect_timeout_s=-1.0", ("connect_timeout_s", "> 0")),
    ("service.tlog_max_mb=-1.0", ("tlog_max_mb",)),
])
def test_bad_config_values(tmp_path, override, words):
    _assert_one_line_error(_run(["--set", override, "--udp", free_port(), "--out", tmp_path / "run"]), *words)


def test_out_under_a_plain_file(tmp_path):
    (tmp_path / "plain").write_text("not a folder")
    _assert_one_line_error(_run(["--udp", free_port(), "--out", tmp_path / "plain" / "run"]), "run folder")


@pytest.mark.parametrize("args, words", [
    (["--sim", "--sysid", 300], ("--sysid", "1..255")),
    (["--udp", 70000], ("--udp", "1..65535")),
    (["--duration", -1], ("--duration",)),
    (["--duration", "inf"], ("--duration",)),
])
def test_bad_flags(tmp_path, args, words):
    port = [] if "--udp" in args else ["--udp", free_port()]
    _assert_one_line_error(_run([*args, *port, "--out", tmp_path / "run"]), *words)


@pytest.mark.parametrize("kind", ["empty", "missing", "folder"])
def test_unreadable_or_empty_key_files(tmp_path, kind):
    key = tmp_path / "key"
    if kind == "empty":
        key.write_bytes(b"")
    elif kind == "folder":
        key.mkdir()
    _assert_one_line_error(_run(["--udp", free_port(), "--signing-key", key, "--out", tmp_path / "run"]),
                           "--signing-key")


def test_a_port_in_use(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
        other.bind(("127.0.0.1", 0))
        port = other.getsockname()[1]
        proc = _run(["--udp", port, "--out", tmp_path / "run"])
    _assert_one_line_error(proc, "cannot listen", str(port))
