"""simbridge: ``--help`` documents every flag, ``docs/frames.md`` states the conventions with a worked example whose
numbers offboard/model/frames.py reproduces, and seeded fault injection (loss, delay, duplicate) works on the wire."""

from __future__ import annotations

import math
import re
import subprocess
import sys
import time

import numpy as np

from simbridge.testing import ROOT, SimbridgeProcess

from offboard.mavlink.protocol import PX4Mode, px4_pack
from offboard.model import frames
from simbridge.faults import FaultInjector

from pymavlink import mavutil  # noqa: E402


def test_help_documents_every_flag():
    out = subprocess.run([sys.executable, "-m", "simbridge", "--help"], cwd=ROOT, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    from simbridge.__main__ import build_parser

    for action in build_parser()._actions:
        for flag in action.option_strings:
            assert flag in text, f"{flag} missing from --help"
        assert action.help, f"{action.option_strings} has no help text"
    for flag in ("--udp", "--bind", "--target", "--personality", "--lockstep", "--no-disturbance", "--loss",
                 "--delay-ms", "--duplicate", "--seed", "--signing-key"):
        assert flag in text
    for name in ("COM_OF_LOSS_T", "GUID_OPTIONS", "GUID_TIMEOUT", "LOCAL_POSITION_NED"):
        assert name in text


def test_docs_frames_worked_example_matches_offboard_frames():
    doc = (ROOT / "docs" / "frames.md").read_text()
    e, w = [0.1, 0.2, -math.pi / 4], [0.05, -0.1, 0.2]
    fmt = lambda v: ", ".join(f"{x:.4f}" for x in v)  # noqa: E731
    assert fmt(frames.enu_to_ned([7, 1, 2])) in doc
    assert fmt(frames.enu_to_ned([0.5, -0.2, 0.1])) in doc
    assert fmt(frames.paper_euler_to_ned_euler(e)) in doc
    assert "[" + fmt(frames.paper_euler_to_ned_quaternion(e)) + "]" in doc
    assert fmt(frames.paper_rates_to_frd_body_rates(e, w)) in doc
    assert "[" + fmt(frames.euler_rates_to_body_rates(e, w)) + "]" in doc
    assert f"{19.6 / 30:.4f}" in doc
    q_east = frames.paper_euler_to_ned_quaternion([0, 0, 0])
    assert f"[{q_east[0]:.4f}, 0, 0, {q_east[3]:.4f}]" in doc
    assert np.allclose(frames.frd_to_flu([0.1, 0.05, -0.1]) * [80, 80, 160], [8, -4, 16])
    for section in ("## Conventions", "## Worked example", "NED", "FRD", "FLU", "time_boot_ms"):
        assert section in doc


def test_px4_custom_mode_packing_matches_pymavlink():
    assert px4_pack(6) == 0x00060000 and PX4Mode["AUTO_LOITER"] == 0x03040000
    for name, expected in (("OFFBOARD", "OFFBOARD"), ("AUTO_LOITER", "LOITER"), ("AUTO_LAND", "LAND"),
                           ("AUTO_RTL", "RTL"), ("AUTO_TAKEOFF", "TAKEOFF"), ("POSCTL", "POSCTL")):
        assert mavutil.interpret_px4_mode(1, PX4Mode[name]) == expected


def test_fault_injector_is_seeded():
    def pattern(seed):
        f = FaultInjector(loss=0.3, duplicate=0.2, seed=seed)
        return [len(f.apply("out", b"x", None, 0.0)) for _ in range(200)]

    assert pattern(5) == pattern(5)
    assert pattern(5) != pattern(6)
    p = pattern(5)
    assert 0.15 < p.count(0) / len(p) < 0.45 and p.count(2) > 0


def test_fault_injection_on_the_wire_loss_duplicate_delay():
    with SimbridgeProcess(["--no-disturbance", "--loss", "0.3", "--duplicate", "0.3", "--delay-ms", "150",
                           "--seed", "7"]) as sb:
        msgs = sb.collect(2.5, {"LOCAL_POSITION_NED"})
        times = [m.time_boot_ms for m in msgs]
        unique = sorted(set(times))
        assert len(unique) > 20
        slots = (unique[-1] - unique[0]) / 20 + 1  # 50 Hz on the vehicle's clock
        received = len(unique) / slots
        assert 0.5 < received < 0.9, f"received {received:.2f} of the stream with 30 % loss"
        assert len(times) > len(unique), "no duplicates with --duplicate 0.3"
        # delay: a TIMESYNC round trip takes at least 2 x 150 ms (lost requests/answers are retried)
        rtt = None
        for k in range(10):
            t0 = time.monotonic()
            sb.conn.mav.timesync_send(0, 1000 + k)
            r = sb.recv("TIMESYNC", 2.0, condition=lambda m, k=k: m.ts1 == 1000 + k)
            if r is not None:
                rtt = time.monotonic() - t0
                break
        assert rtt is not None and rtt >= 0.3
        stats = sb.stop()
    assert stats["fault_out_dropped"] > 0 and stats["fault_out_duplicated"] > 0 and stats["fault_out_delayed"] > 0


def test_bad_flags_are_refused():
    for args in (["--loss", "1.5"], ["--bind", "255.255.255.255:14550"], ["--target", "224.0.0.1:14550"],
                 ["--personality", "inav"]):
        out = subprocess.run([sys.executable, "-m", "simbridge", *args, "--timeout", "1"], cwd=ROOT,
                             capture_output=True, text=True, timeout=60)
        assert out.returncode != 0, args
        assert re.search(r"error", out.stderr), out.stderr


def test_in_process_api_takeoff_hold_land(cfg):
    """The classes the offboard service (issue 4) can use without a socket: SimVehicle + an Autopilot."""
    from simbridge.options import BridgeOptions
    from simbridge.vehicle import SimVehicle
    from simbridge.autopilot import make_autopilot

    v = SimVehicle(cfg, disturbance=False)
    ap = make_autopilot(v, BridgeOptions(), log=lambda text: None)

    def run(seconds):
        for _ in range(int(seconds / v.dt_s)):
            ap.tick()
            v.step(*ap.actuation())
        ap.outbox.clear()

    ap.arm()
    ap.set_px4_mode(PX4Mode["AUTO_TAKEOFF"])
    run(5.0)
    assert ap.mode_name() == "AUTO_LOITER" and abs(v.x[2] - 2.5) < 0.1  # MIS_TAKEOFF_ALT
    assert np.allclose(v.x[0:2], [7.0, 1.0], atol=0.05)
    ap.set_px4_mode(PX4Mode["AUTO_LAND"])
    run(6.0)
    assert v.on_ground() and not ap.armed  # landed, then COM_DISARM_LAND
