"""simbridge on a hostile link (issue 10): single packets that used to end the process, nonsense parameters,
strangers that took the telemetry or swelled the peer table, and a signed command replayed to a restarted simbridge.
Every vehicle here is a separate ``python -m simbridge`` process driven with plain pymavlink over loopback.
"""

from __future__ import annotations

import hashlib
import math
import socket
import time

import pytest

from simbridge.testing import SimbridgeProcess

from pymavlink import mavutil  # noqa: E402

M = mavutil.mavlink
ORIGIN = (47.397742, 8.545594, 488.0)  # simbridge's default home origin (PX4 SITL's)


def _alive(sb) -> bool:
    return sb.proc is not None and sb.proc.poll() is None


def _raw_socket():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.05)
    return s


def _home_ok(home) -> bool:
    return (home is not None and abs(home.latitude / 1e7 - ORIGIN[0]) < 0.01
            and abs(home.longitude / 1e7 - ORIGIN[1]) < 0.01 and abs(home.altitude / 1000 - ORIGIN[2]) < 50)


# ------------------------------------------------------------------------------------------- packets that crashed it
def test_set_message_interval_of_3e9_us_is_denied_not_a_crash():
    """c5da0f8 took 3e9 us (steps of 1 ms: fine) and died of struct.error when GET_MESSAGE_INTERVAL reported it in
    MESSAGE_INTERVAL's int32 interval_us. Now longer than int32 microseconds is DENIED; the longest valid one
    round-trips."""
    with SimbridgeProcess(["--no-disturbance"]) as sb:
        first = sb.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 3e9)
        ack = sb.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE)
        assert ack is not None and _alive(sb), f"simbridge died reporting the interval:\n{sb.log()}"
        assert first.result == M.MAV_RESULT_DENIED
        mi = sb.recv("MESSAGE_INTERVAL", 2.0)
        assert mi.message_id == M.MAVLINK_MSG_ID_ATTITUDE and mi.interval_us == 20000  # unchanged (50 Hz)
        assert sb.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 2e9).result == \
            M.MAV_RESULT_ACCEPTED
        assert sb.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE).result == M.MAV_RESULT_ACCEPTED
        assert sb.recv("MESSAGE_INTERVAL", 2.0).interval_us == 2_000_000_000
        assert sb.recv("HEARTBEAT", 3.0) is not None
        stats = sb.stop()
    assert stats["handler_errors"] == 0 and stats["unpackable_messages"] == 0


def test_do_set_home_at_latitude_1e30_is_denied_not_a_crash():
    """COMMAND_LONG DO_SET_HOME, latitude 1e30: c5da0f8 accepted it and died building HOME_POSITION (int32 degE7)."""
    with SimbridgeProcess(["--no-disturbance"]) as sb:
        first = sb.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 1e30, 8.5, 488.0)
        ack = sb.command(M.MAV_CMD_GET_HOME_POSITION)
        home = sb.recv("HOME_POSITION", 2.0)
        assert ack is not None and _alive(sb), f"simbridge died building HOME_POSITION:\n{sb.log()}"
        assert first.result == M.MAV_RESULT_DENIED
        assert _home_ok(home), home  # unchanged
        for bad in ((90.5, 8.5, 488.0), (47.0, 181.0, 488.0), (math.nan, 8.5, 488.0), (47.0, 8.5, math.inf)):
            assert sb.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, *bad).result == M.MAV_RESULT_DENIED, bad
        assert sb.statustexts("DO_SET_HOME denied")
        assert sb.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 47.3978, 8.5457, 500.0).result == M.MAV_RESULT_ACCEPTED
        sb.command(M.MAV_CMD_GET_HOME_POSITION)
        home = sb.recv("HOME_POSITION", 2.0)
        assert abs(home.latitude - 473978000) <= 10 and abs(home.altitude - 500000) <= 2  # float32 params
        stats = sb.stop()
    assert stats["commands_denied_range"] == 5 and stats["handler_errors"] == 0


def test_command_int_set_home_3000_km_up_is_denied_not_a_crash():
    """COMMAND_INT DO_SET_HOME at 3000 km altitude (z is a float32 in m): HOME_POSITION's int32 mm overflowed."""
    with SimbridgeProcess(["--no-disturbance"]) as sb:
        mav = sb.conn.mav

        def set_home_int(lat_e7, lon_e7, alt_m):
            mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 0, lat_e7, lon_e7,
                                 alt_m)
            return sb.recv("COMMAND_ACK", 3.0, condition=lambda m: m.command == M.MAV_CMD_DO_SET_HOME)

        first = set_home_int(473977420, 85455940, 3e6)
        ack = sb.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        home = sb.recv("HOME_POSITION", 2.0)
        assert ack is not None and _alive(sb), f"simbridge died building HOME_POSITION:\n{sb.log()}"
        assert first.result == M.MAV_RESULT_DENIED and _home_ok(home)
        assert set_home_int(900000001, 85455940, 488.0).result == M.MAV_RESULT_DENIED  # 90.0000001 deg
        assert set_home_int(-2**31, 2**31 - 1, 488.0).result == M.MAV_RESULT_DENIED
        assert set_home_int(473977420, 85455940, 520.0).result == M.MAV_RESULT_ACCEPTED
        sb.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        assert abs(sb.recv("HOME_POSITION", 2.0).altitude - 520000) <= 2
        stats = sb.stop()
    assert stats["handler_errors"] == 0 and stats["unpackable_messages"] == 0


def test_a_home_position_stream_survives_a_set_home_at_latitude_1e30():
    """The same through the HOME_POSITION stream: c5da0f8 died at the next scheduled HOME_POSITION."""
    with SimbridgeProcess(["--no-disturbance", "--rate", "HOME_POSITION=20"]) as sb:
        assert _home_ok(sb.recv("HOME_POSITION", 2.0))
        sb.conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 1e30, 8.5, 488.0)
        sb.conn.mav.command_int_send(1, 1, M.MAV_FRAME_GLOBAL, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 0, 0, 473977420,
                                     85455940, 3e6)
        homes = sb.collect(1.5, {"HOME_POSITION"})
        # the stream goes on past the set-homes (how many a second is bench/stream_rates.py's figure)
        assert _alive(sb) and len(homes) >= 2, f"{len(homes)} HOME_POSITION in 1.5 s\n{sb.log()}"
        assert all(_home_ok(h) for h in homes)
        stats = sb.stop()
    assert stats["commands_denied_range"] == 2


# ------------------------------------------------------------------------------------------------------- parameters
def test_out_of_range_param_set_is_refused_with_the_unchanged_value():
    """c5da0f8 took MC_ROLLRATE_MAX = -1.8 and SIM_RATE_BW_Y = -5.2 from anyone. Now the unchanged value answers,
    a STATUSTEXT says why, and it is counted; an in-range value is still taken."""
    with SimbridgeProcess(["--no-disturbance"]) as sb:
        mav = sb.conn.mav

        def param_set(name: str, value: float):
            mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
            return sb.recv("PARAM_VALUE", 3.0, condition=lambda m: m.param_id == name)

        assert param_set("MC_ROLLRATE_MAX", -1.8).param_value == 220.0
        assert param_set("SIM_RATE_BW_Y", -5.2).param_value == 80.0
        assert param_set("MC_ROLL_P", math.nan).param_value == 60.0
        assert param_set("COM_OF_LOSS_T", 1e9).param_value == 1.0
        assert sb.statustexts("Param refused")
        assert param_set("MC_ROLLRATE_MAX", 300.0).param_value == 300.0
        mav.param_request_read_send(1, 1, b"SIM_RATE_BW_Y", -1)
        assert sb.recv("PARAM_VALUE", 3.0, condition=lambda m: m.param_id == "SIM_RATE_BW_Y").param_value == 80.0
        stats = sb.stop()
    assert stats["params_rejected"] == 4


def test_every_parameter_has_a_range_that_holds_its_default(cfg):
    from simbridge.autopilot import make_autopilot
    from simbridge.autopilot.params import PARAM_RANGES
    from simbridge.options import DEFAULT_PARAMS, BridgeOptions
    from simbridge.vehicle import SimVehicle

    for personality, table in DEFAULT_PARAMS.items():
        for name, (value, _) in table.items():
            lo, hi = PARAM_RANGES[personality][name]
            assert lo <= value <= hi, (personality, name)
    # ArduCopter answers the same way (in process: the handler is shared, the ranges are not)
    ap = make_autopilot(SimVehicle(cfg, disturbance=False), BridgeOptions(personality="ardupilot"),
                        log=lambda text: None)
    enc, parser = M.MAVLink(None, 255, 190), M.MAVLink(None, 1, 1)
    for name, value, expect in (("LAND_SPEED", 5, 50.0), ("GUID_TIMEOUT", 0.0, 3.0), ("DISARM_DELAY", 300, 10.0),
                                ("ATC_RATE_R_MAX", -1.0, 220.0), ("LAND_SPEED", 80, 80.0)):
        (msg,) = parser.parse_buffer(enc.param_set_encode(1, 1, name.encode(), value, 0).pack(enc))
        ap.handle(msg)
        (reply,) = [m for m in ap.outbox if m.get_type() == "PARAM_VALUE"]
        ap.outbox.clear()
        assert reply.param_value == expect, name
    assert ap.counters["params_rejected"] == 4


# ------------------------------------------------------------------------------------------------------------ peers
def test_a_stranger_that_talks_first_does_not_take_the_telemetry():
    """c5da0f8 sent the streams only to live peers once there was one, so one HEARTBEAT from a stranger, before the
    real client had said anything, took every stream away from the configured port for 5 s. Now the target always
    gets them, one-shot senders get nothing, and (issue 23: on an unsigned link no rule tells a stranger from a
    peer) neither does a stranger that keeps talking, its sequence number moving on."""
    with SimbridgeProcess(["--no-disturbance"]) as sb:
        vehicle = sb.vehicle_address
        stranger = _raw_socket()
        enc = M.MAVLink(None, 77, 190)
        hb = enc.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(enc)
        try:
            stranger.sendto(b"\xfe\x05" + bytes(3), vehicle)
            stranger.sendto(hb, vehicle)
            time.sleep(0.1)
            got = sb.collect(1.5, {"LOCAL_POSITION_NED", "HEARTBEAT"})
            assert sum(m.get_type() == "LOCAL_POSITION_NED" for m in got) >= 40, "the client lost its telemetry"
            assert any(m.get_type() == "HEARTBEAT" for m in got)
            stolen = 0
            for _ in range(200):
                try:
                    stranger.recvfrom(65535)
                    stolen += 1
                except OSError:
                    break
            assert stolen == 0, "a one-shot sender got the streams"
            stranger.sendto(hb, vehicle)  # the same datagram again is no proof of a live stream
            enc.seq = 1
            stranger.sendto(enc.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(enc), vehicle)
            # heard twice, in sequence: a peer at c5da0f8, sharing the streams; unsigned, nobody is now (issue 23)
            time.sleep(0.3)
            got = sb.collect(1.0, {"LOCAL_POSITION_NED"})
            assert len(got) >= 2, "the test's own stream goes on"  # (its rate: bench/stream_rates.py)
            stranger.settimeout(0.5)
            with pytest.raises(OSError):
                stranger.recvfrom(65535)
        finally:
            stranger.close()
        stats = sb.stop()
    assert stats["peers_admitted"] == 0


def test_20000_one_shot_senders_change_nothing_in_a_lockstep_loop():
    """c5da0f8 made every sender of one valid message a peer, kept it forever and scanned the table on every send:
    20,000 one-shot senders sent every lockstep frame to thousands of addresses. Now none of them is a peer: the
    frames go to the client alone."""
    frames = 2000
    with SimbridgeProcess(["--lockstep", "--no-disturbance"]) as sb:
        vehicle = sb.vehicle_address
        enc = M.MAVLink(None, 77, 190)
        hb = enc.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(enc)
        mav = sb.conn.mav
        lost = 0
        for i in range(frames):
            for _ in range(10):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                try:
                    s.sendto(hb, vehicle)
                finally:
                    s.close()
            mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.0)
            if sb.frame(timeout=2.0) is None:
                lost += 1
        stats = sb.stop()
    assert lost == 0
    assert stats["setpoints_accepted"] == frames
    # one datagram per frame, plus the 1 Hz wall-clock streams: nothing went to the strangers
    assert stats["datagrams_out"] <= frames + 20 * stats["wall_time_s"] + 20, stats
    assert stats["peers"] <= 8 and stats["peers_admitted"] <= 1, stats


def test_the_peer_table_is_bounded_and_expires(cfg):
    """(Signed: on an unsigned link nobody but the target and --peer is ever a peer, issue 23.)"""
    from offboard.mavlink.signing import signing_timestamp_now
    from simbridge.link import MAX_PEERS, LinkSigning, UdpLink

    key = bytes(range(32))
    link = UdpLink(log=lambda text: None, signing=LinkSigning(key))
    link.PEER_TIMEOUT_S = 0.5
    enc = M.MAVLink(None, 77, 190)
    enc.signing.secret_key, enc.signing.sign_outgoing, enc.signing.timestamp = key, True, signing_timestamp_now()
    socks = [_raw_socket() for _ in range(3 * MAX_PEERS)]
    try:
        for rnd in range(2):
            enc.seq = rnd
            for s in socks:  # each its own signed frame (a copy of one would be a replay)
                s.sendto(enc.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(enc),
                         link.local_address)
            deadline = time.monotonic() + 5.0
            while link.counters["datagrams_in"] < (rnd + 1) * len(socks) and time.monotonic() < deadline:
                link.poll(0.05)
        assert len(link.peers) == MAX_PEERS and link.counters["peers_refused"] == 2 * MAX_PEERS
        first = socks[0].getsockname()
        assert first in link.peers and link._destinations()[0] == link.target
        time.sleep(0.6)
        link._next_prune = 0.0
        assert link._destinations() == [link.target] and not link.peers
    finally:
        for s in socks:
            s.close()
        link.close()


# ------------------------------------------------------------------------------------------ replay after restart
def _signed_arm_packet(key: bytes, link_id: int = 0) -> tuple[object, bytes]:
    from offboard.mavlink.signing import signing_timestamp_now

    mav = M.MAVLink(None, 255, 190)
    mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = key, True, link_id
    mav.signing.timestamp = signing_timestamp_now()
    return mav, mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)


def _armed(sb) -> bool:
    hb = sb.recv("HEARTBEAT", 3.0)
    return bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)


def _replay_after_restart(tmp_path, hard_kill: bool) -> None:
    key = hashlib.sha256(b"replay test key").digest()
    key_file = tmp_path / "key.bin"
    key_file.write_bytes(key)
    args = ["--no-disturbance", "--signing-key", str(key_file)]
    with SimbridgeProcess(args, signing_key=key) as sb:
        mav, arm = _signed_arm_packet(key)
        sb.conn.port.sendto(arm, sb.vehicle_address)  # captured by an eavesdropper on the way
        assert sb.recv("COMMAND_ACK", 3.0).result == M.MAV_RESULT_ACCEPTED and _armed(sb)
        disarm = mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)
        sb.conn.port.sendto(disarm, sb.vehicle_address)
        assert sb.recv("COMMAND_ACK", 3.0).result == M.MAV_RESULT_ACCEPTED and not _armed(sb)
        if hard_kill:
            time.sleep(0.6)  # a signed command is saved within 0.2 s
            sb.proc.kill()
            sb.proc.wait(10)
    with SimbridgeProcess(args, signing_key=key) as sb:  # restarted, well inside the one-minute window
        sb.conn.port.sendto(arm, sb.vehicle_address)
        assert sb.recv("COMMAND_ACK", 1.5) is None, "the replayed ARM was answered"
        assert not _armed(sb), "a replayed signed ARM armed the restarted simbridge"
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED  # a live client: fine
        stats = sb.stop()
    assert stats["signature_rejected"] >= 1 and stats["armed"]
    assert (tmp_path / "key.bin.simbridge-sysid1.signing-state").exists()  # next to the key


def test_a_signed_arm_replayed_to_a_restarted_simbridge_is_refused(tmp_path):
    _replay_after_restart(tmp_path, hard_kill=False)


def test_a_signed_arm_replayed_after_a_hard_kill_is_refused(tmp_path):
    _replay_after_restart(tmp_path, hard_kill=True)


def test_signing_state_round_trip(tmp_path):
    from offboard.mavlink.signing import SigningState

    key, other = bytes(range(32)), bytes(32)
    a = M.MAVLink(None, 1, 1)
    a.signing.secret_key, a.signing.timestamp = key, 1000
    a.signing.stream_timestamps.update({(0, 255, 190): 5000, (1, 2, 3): 7})
    state = SigningState(tmp_path / "s.json", key)
    state.check_writable()
    state.save(a.signing)
    assert [p.name for p in tmp_path.iterdir()] == ["s.json"]  # no temporary file left behind
    b = M.MAVLink(None, 1, 1)
    b.signing.timestamp = 10
    assert state.restore(b.signing) == 2
    assert b.signing.stream_timestamps == {(0, 255, 190): 5000, (1, 2, 3): 7} and b.signing.timestamp == 1001
    c = M.MAVLink(None, 1, 1)
    assert SigningState(tmp_path / "s.json", other).restore(c.signing) == 0  # another key's state: ignored
    (tmp_path / "s.json").write_text("{not json")
    with pytest.raises(ValueError, match="corrupt"):
        state.restore(c.signing)
    with pytest.raises(ValueError):
        SigningState(tmp_path / "missing" / "s.json", key).check_writable()


# ------------------------------------------------------------------------------------------------ bad local input
BAD_FLAGS = [["--udp", "70000"], ["--udp", "0"], ["--sysid", "300"], ["--compid", "0"],
             ["--lockstep-period-ms", "inf"], ["--lockstep-period-ms", "nan"], ["--lockstep-spin-us", "-1"],
             ["--lockstep-spin-us", "1e9"], ["--lockstep-spin-us", "nan"], ["--stats", "{plain}/s.json"],
             ["--stats", "{tmp}/no/such/dir.json"], ["--duration", "-1"], ["--duration", "nan"], ["--timeout", "-5"],
             ["--param", "MC_ROLL_P=nan"], ["--param", "MC_ROLLRATE_MAX=-1.8"], ["--rate", "ATTITUDE=nan"],
             ["--rate", "ATTITUDE=-3"], ["--delay-ms", "inf"], ["--initial-position", "nan", "0", "0"],
             ["--initial-position", "0", "0", "1e9"], ["--initial-yaw", "inf"],
             ["--signing-key", "{tmp}/key", "--signing-state", "{plain}/state"]]


@pytest.mark.parametrize("args", BAD_FLAGS, ids=lambda a: " ".join(a))
def test_bad_flags_are_one_line_errors(tmp_path, args):
    """Each of these was a traceback (--udp 70000, --sysid 300, --lockstep-period-ms inf, an unwritable --stats),
    or was taken silently (--param MC_ROLL_P=nan), or exited 0 at once (--duration -1), on c5da0f8."""
    import subprocess
    import sys

    from simbridge.testing import ROOT

    plain = tmp_path / "plain"
    plain.write_text("x")
    (tmp_path / "key").write_bytes(bytes(range(32)))  # a key (32 NUL bytes is not one: issue 23) ...
    (tmp_path / "key").chmod(0o600)  # ... that only its owner reads (else a warning line: issue 23)
    args = [a.format(plain=plain, tmp=tmp_path) for a in args]
    out = subprocess.run([sys.executable, "-m", "simbridge", "--timeout", "3", *args], cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    lines = out.stderr.strip().splitlines()
    assert out.returncode != 0, out.stderr
    assert "Traceback" not in out.stderr and len(lines) == 1 and "error" in lines[0], out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["key", "plain"]  # nothing left behind


# -------------------------------------------------------------------------------------- the service and a stranger
def test_a_stranger_sending_junk_and_heartbeats_does_not_stop_the_service(tmp_path):
    """From before the service starts to its end, a stranger sends junk and, from a new port each second, one
    HEARTBEAT. On c5da0f8 each one took simbridge's telemetry for 5 s, so the service never found its vehicle."""
    import json
    import threading

    from service_procs import Proc, free_port

    port, sim_port = free_port(), free_port()
    stop = threading.Event()
    enc = M.MAVLink(None, 77, 190)
    hb = enc.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(enc)

    def stranger():
        for _ in range(600):  # bounded: 60 s at most
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                s.sendto(b"\xfd\xff" + bytes(8), ("127.0.0.1", sim_port))
                s.sendto(hb, ("127.0.0.1", sim_port))
            finally:
                s.close()
            if stop.wait(0.1):
                return

    with Proc("simbridge", ["--udp", port, "--bind", f"127.0.0.1:{sim_port}", "--lockstep", "--timeout", 120,
                            "--stats", tmp_path / "stats.json"], tmp_path, "sim") as sim:
        t = threading.Thread(target=stranger, daemon=True)
        t.start()
        try:
            time.sleep(3.0)  # simbridge is up and the stranger has spoken many times before the service starts
            args = ["--udp", port, "--lockstep", "--output", "torque", "--duration", 4, "--out", tmp_path / "run",
                    "--no-zenoh"]
            with Proc("offboard", args, tmp_path, "service", timeout_s=120) as svc:
                code = svc.wait(120)
        finally:
            stop.set()
            t.join(5)
        sim.interrupt()
        sim.wait(30)
    assert code == 0, svc.stderr[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["ran_to_end"] and s["sim_s"] >= 3.99
    st = json.loads((tmp_path / "stats.json").read_text())
    assert st["bad_datagrams"] >= 20 and st["peers_admitted"] <= 1, st
