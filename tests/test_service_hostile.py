"""Hostile links against the service (issue 10), full loop over loopback: simbridge in lockstep and the service in
their own processes, the attackers on their own sockets (tests/hostile.py). Each attack here broke the service at
c5da0f8; each test says what it did then.

Pinning is what most of them meet: the vehicle is the first autopilot that *answers* (not the first HEARTBEAT), and
after that only its address is heard and only it is sent to. Anything else on the port is counted
(``summary.json`` ``link``) and ignored, and the flight is the clean flight: in lockstep, the same to the last bit.
"""

from __future__ import annotations

import json
import socket
import threading
import time

import pytest

from hostile import (Attacker, M, clock_jump, frame, heartbeats, random_bytes, spoofed_mode, strangers,
                     truncated_headers, unknown_flood, wild_state)
from service_procs import Proc, free_port, wait_for

ENTERED = "armed and in OFFBOARD"


def _rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/statm") as f:
            return int(f.read().split()[1]) * 4096 / (1024 * 1024)
    except (OSError, ValueError):
        return None


PACED = ("--sim-args=--delay-ms 0.5",)  # 0.5 ms each way: a lockstep step takes >= 1 ms of wall time


def fly(tmp, name: str, duration_s: float, attack=None, before=None, extra=(), timeout_s: float = 300.0,
        paced: bool = True):
    """A lockstep flight of the paper scenario (torque output, built-in vehicle). ``before(port)`` starts attackers
    before the service listens; ``attack(port, svc)`` runs once the vehicle is in offboard. ``paced``: the built-in
    vehicle delays every datagram by 0.5 ms each way, so the flight lasts at least its duration in wall time
    whatever the loop's speed, and an attack that runs for some wall seconds (or sends at some rate) meets the
    flight (lockstep: the delay changes no bit of the flight). Returns (exit code, summary or None, service stderr,
    RSS samples of the service in flight (MiB))."""
    port = free_port()
    out = tmp / name
    early = before(port) if before is not None else []
    rss = []
    try:
        args = ["--sim", "--lockstep", "--udp", port, "--output", "torque", "--duration", duration_s, "--out", out,
                "--no-zenoh", *(PACED if paced else ()), *extra]
        with Proc("offboard", args, tmp, name, timeout_s=timeout_s) as svc:
            entered = wait_for(lambda: ENTERED in svc.stderr or svc.proc.poll() is not None, 90.0)
            if entered and svc.proc.poll() is None:
                rss.append(_rss_mb(svc.proc.pid))
                if attack is not None:
                    attack(port, svc)
            sampler = threading.Thread(target=_sample, args=(svc, rss), daemon=True)
            sampler.start()
            code = svc.wait()
            sampler.join(5)
    finally:
        for a in early:
            a.stop()
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return code, summary, svc.stderr, [r for r in rss if r is not None]


def _sample(svc, rss: list) -> None:
    while svc.proc.poll() is None:
        rss.append(_rss_mb(svc.proc.pid))
        time.sleep(0.25)


def _during(*bodies, settle_s: float = 0.0):
    """An ``attack``: start one attacker per body once in offboard; they run until the flight ends."""
    def attack(port, svc):
        time.sleep(settle_s)
        started = [Attacker(port, b) for b in bodies]
        for a in started:
            a.start()
        svc.attackers = started
        threading.Thread(target=lambda: (svc.proc.wait(), [a.stop() for a in started]), daemon=True).start()
    return attack


def _assert_flown(code, s, err, duration_s: float, max_resends: int = 0):
    assert code == 0, err[-3000:]
    assert s["ran_to_end"] and not s["nonfinite"] and s["stop_reason"] == "", err[-2000:]
    assert s["sim_s"] == pytest.approx(duration_s, abs=0.002), "flown to the end, on the vehicle's clock"
    assert s["offboard_reentries"] == 0 and s["lockstep_resends"] <= max_resends, s["lockstep_resends"]


# ------------------------------------------------------------------------------------------------- the clean flight
@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """30 s clean lockstep flight: what every attacked flight must match."""
    tmp = tmp_path_factory.mktemp("clean")
    code, s, err, rss = fly(tmp, "clean", 30.0, paced=False)
    _assert_flown(code, s, err, 30.0, max_resends=5)  # (a stalled exchange's resend: see the all-at-once test)
    return s


def test_all_remote_attacks_at_once_leave_the_track_as_clean(tmp_path, clean):
    """Impostor HEARTBEATs before the vehicle, then spoofed mode, wild state, random bytes, truncated headers, the
    clock jump and an unknown-message flood, all from other addresses through a 30 s flight: the true track is the
    clean one (in lockstep, to the last digit; within the issue's clean RMS + 10 % in any case)."""
    def impostors(port):
        return _start([Attacker(port, heartbeats(7)), Attacker(port, heartbeats(1))])
    code, s, err, rss = fly(tmp_path, "attacked", 30.0, before=impostors, attack=_during(
        spoofed_mode(), wild_state(), random_bytes(), truncated_headers(), clock_jump(),
        unknown_flood(rate_hz=20000)), paced=False)
    # a lockstep exchange the loaded machine stalled for LOCKSTEP_RESEND_S (0.5 s of wall) is resent, and a resend
    # steps the vehicle once more (measured once in a fresh clone's full run beside other jobs: 1 resend): then the
    # track is held to the clean RMS + 10 % only, not to the last digit (a wall-clock event, not an attack's)
    _assert_flown(code, s, err, 30.0, max_resends=5)
    for w in ("10-30",):
        assert s["rms_position_m"][w] <= 1.10 * clean["rms_position_m"][w], (s["rms_position_m"], clean)
        if s["lockstep_resends"] == 0 and clean["lockstep_resends"] == 0:
            assert s["rms_position_m"][w] == pytest.approx(clean["rms_position_m"][w], rel=1e-9), "lockstep: same"
    assert s["rms_attitude_rad"]["10-60"] <= 1.10 * clean["rms_attitude_rad"]["10-60"]
    assert s["tracked"] is True and clean["tracked"] is True
    # (unpaced, to the last digit of the clean flight: 30 s take 4-6 s of wall time now; the flood alone is 20,000
    # a second, so half a second of it passes this)
    assert s["link"]["foreign_datagrams"] > 10000 and s["link"]["foreign_addresses"] >= 8
    assert s["state_messages_rejected"] == 0, "nothing foreign got as far as the decoder"
    print(f"clean RMS {clean['rms_position_m']} attacked RMS {s['rms_position_m']}; link {s['link']}")


def _start(attackers):
    for a in attackers:
        a.start()
    return attackers


# ----------------------------------------------------------------------------------------- one attack per flight
def test_heartbeat_race_does_not_capture_the_service(tmp_path):
    """c5da0f8: the first HEARTBEAT won, so an impostor's (here sysid 7) that came before the vehicle's captured the
    service, which failed 20 s later. Now the vehicle is the one that answers a request; the impostor was asked and
    said nothing. (One with the vehicle's own sysid from another port: test_service_link.py, and the all-at-once
    flight above.)"""
    code, s, err, _ = fly(tmp_path, "race", 3.0, before=lambda port: _start([Attacker(port, heartbeats(7))]))
    assert "found vehicle sysid 1" in err and "sysid 7" not in err.split("found vehicle")[1][:20], err[-2000:]
    _assert_flown(code, s, err, 3.0)


def test_spoofed_mode_from_another_address_changes_nothing(tmp_path):
    """c5da0f8: HEARTBEATs as the vehicle saying AUTO/LOITER made the service stop flying (re-entries, the real
    vehicle still in OFFBOARD drifting off)."""
    code, s, err, _ = fly(tmp_path, "mode", 6.0, attack=_during(spoofed_mode(burst=100)))
    assert "left offboard" not in err, err[-2000:]
    _assert_flown(code, s, err, 6.0)
    assert s["link"]["foreign_datagrams"] >= 100  # the burst, whatever the loop's speed; then 100 Hz


def test_wild_state_from_another_address_is_not_flown(tmp_path):
    """c5da0f8: the attacker got every setpoint (so the vehicle's clock) and sent its wild ATTITUDE and
    LOCAL_POSITION_NED as the next state; the service flew on it. Now it gets nothing and is not heard."""
    holder = {}

    def attack(port, svc):
        a = Attacker(port, wild_state())
        a.start()
        holder["a"] = a
        threading.Thread(target=lambda: (svc.proc.wait(), a.stop()), daemon=True).start()
    code, s, err, _ = fly(tmp_path, "wild", 6.0, attack=attack)
    a = holder["a"]
    assert a.received == 0, f"the attacker got {a.received} datagrams from the service"
    _assert_flown(code, s, err, 6.0)
    assert s["max_abs_position_error_m"]["overall"] < 5.0, "the flight never saw the attacker's state"
    assert s["state_messages"] == 2 * s["setpoints_sent"] and a.sent > 500


def test_random_bytes_and_truncated_headers_do_not_stall_the_parser(tmp_path):
    """c5da0f8: one parser ran across all datagrams, so junk from any sender (and above all a 10-byte datagram whose
    header claims 255 bytes) swallowed the vehicle's next replies: a lockstep flight was lost within seconds."""
    code, s, err, _ = fly(tmp_path, "junk", 6.0, attack=_during(random_bytes(0.001), truncated_headers(0.002)))
    _assert_flown(code, s, err, 6.0)
    assert s["link"]["foreign_datagrams"] >= 1000
    assert s["state_messages"] == 2 * s["setpoints_sent"], "every state the vehicle sent was read"


def test_one_clock_jump_packet_does_not_end_the_mission(tmp_path):
    """c5da0f8: one ATTITUDE + LOCAL_POSITION_NED with time_boot_ms = 0xFFFFFFF0 made the reference clock jump past
    the duration: the mission ended early, reported completed, exit 0."""
    code, s, err, _ = fly(tmp_path, "clock", 6.0, attack=_during(clock_jump(), settle_s=1.0))
    _assert_flown(code, s, err, 6.0)
    assert s["link"]["foreign_datagrams"] >= 1


def test_strangers_get_nothing_and_do_not_starve_the_loop(tmp_path):
    """c5da0f8: udpin sent every setpoint to every address that ever sent one datagram (about 1,100 a second each);
    300 of them starved the loop and the vehicle was lost. Now a stranger gets nothing back."""
    got = {}

    def attack(port, svc):
        time.sleep(0.5)
        got["used"] = set()
        got["one"] = strangers(port, 1, 1.0, got["used"])
        got["many"] = strangers(port, 300, 2.0, got["used"])
    code, s, err, _ = fly(tmp_path, "strangers", 8.0, attack=attack)
    assert got["one"] == [0], "a stranger that sent one datagram got something back"
    assert sum(got["many"]) == 0, f"{sum(1 for g in got['many'] if g)} of 300 strangers got datagrams"
    _assert_flown(code, s, err, 8.0)
    assert s["link"]["foreign_datagrams"] >= 301 and s["link"]["foreign_addresses"] >= len(got["used"]) >= 300


def test_unknown_message_flood_against_a_signed_flight(tmp_path):
    """c5da0f8: frames with unknown message ids skip the signature check and were stored per sender and id (+100 MB
    in 30 s with signing on), and the flood wrecked a signed flight. Now they are dropped before any per-stream
    storage (another address: unparsed; the vehicle's: unknown ids refused at once), memory stays flat and the
    signed flight flies as it would."""
    key = tmp_path / "key"
    key.write_bytes(bytes(range(32)))
    # (state_timeout_s 3 s: two answers in a row lost to the overflow below, each followed by the 0.5 s resend, ran
    # past the default 1 s once in CI at 86fe24b, "vehicle lost" at 2.8 s; the timeout is not what this test is about)
    code, s, err, rss = fly(tmp_path, "flood", 8.0, attack=_during(unknown_flood(signed_like=True)),
                            extra=["--signing-key", key, "--set", "service.state_timeout_s=3"])
    assert len(rss) >= 4 and max(rss) - rss[0] < 25.0, f"service RSS {rss[0]:.0f} -> {max(rss):.0f} MiB"
    # A flood of ~100,000 datagrams a second overflows the service's UDP receive buffer now and then, and the kernel
    # drops the vehicle's answer with the flood's (seen on 2e0221c too, 3-7 times in 8 s on this host in Dec 2026):
    # the lockstep resend (0.5 s) is the designed recovery, so a few are allowed; every state still arrives once.
    _assert_flown(code, s, err, 8.0, max_resends=16)
    assert s["link"]["foreign_datagrams"] >= 10000
    assert s["state_messages"] == 2 * s["setpoints_sent"] - 2 * s["lockstep_resends"] or \
        s["state_messages"] == 2 * s["setpoints_sent"], (s["state_messages"], s["setpoints_sent"])


def test_a_disarm_in_flight_ends_the_flight_as_lost(tmp_path):
    """c5da0f8 never looked at the armed state in flight: a vehicle that crashed and was disarmed was "flown" to the
    end, exit 0, completed. Here a GCS force-disarms the vehicle 1.5 s (wall) into a 30 s flight; the service calls
    it lost (exit 2, not completed, not tracked, the reason in summary.json) and does not fly on. (A disarm is
    believed on two HEARTBEATs, which a lockstep sim sends on the wall clock while the loop runs faster than real
    time: here at 10 Hz, so the flight cannot end before they come, however fast the loop.)"""
    port, sim_port = free_port(), free_port()
    enc = M.MAVLink(None)
    with Proc("simbridge", ["--udp", port, "--bind", f"127.0.0.1:{sim_port}", "--lockstep", "--timeout", 120,
                            "--rate", "HEARTBEAT=10"], tmp_path, "sim"):
        args = ["--udp", port, "--lockstep", "--output", "torque", "--duration", 30, "--out", tmp_path / "run",
                "--no-zenoh"]
        with Proc("offboard", args, tmp_path, "service", timeout_s=120) as svc:
            assert wait_for(lambda: ENTERED in svc.stderr, 60.0), svc.stderr
            time.sleep(1.5)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
                cmd = enc.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
                for k in range(3):
                    gcs.sendto(frame(cmd, 250, 190, k), ("127.0.0.1", sim_port))
            code = svc.wait(60)
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert code == 2, svc.stderr[-2000:]
    # the disarmed vehicle falls: its landing (EXTENDED_SYS_STATE ON_GROUND after IN_AIR) may be believed before the
    # second HEARTBEAT that says disarmed (a loaded host, the lockstep loop well ahead of the wall-clock HEARTBEATs):
    # either is the true reason, and either ends the flight as lost
    assert ("disarmed in flight" in s["stop_reason"] or "on the ground in flight" in s["stop_reason"]) \
        and not s["ran_to_end"], s["stop_reason"]
    assert s["tracked"] is False and s["lost_at_s"] == pytest.approx(s["sim_s"])
    assert s["sim_s"] < 25.0, "it did not fly on"
