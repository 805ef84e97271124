"""Full loop over localhost, in separate processes, as a user runs it: simbridge (lockstep) + the offboard service
(+ a Zenoh router in the test)."""

import json
import math
import socket

import numpy as np
import pytest

from conftest import PAPER
from offboard.sim import run_simulation
from service_procs import Proc, ZenohCollector, free_port, wait_for, zenoh_client_config


@pytest.fixture(scope="module")
def torque_flight(tmp_path_factory, cfg):
    """The paper scenario, 60 s, torque output, built-in sim in lockstep, telemetry to the test's router."""
    tmp = tmp_path_factory.mktemp("torque")
    tcp = free_port(socket.SOCK_STREAM)
    col = ZenohCollector(tcp)
    try:
        args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--out", tmp / "run",
                "--zenoh-config", zenoh_client_config(tmp, tcp), "--vehicle", "uav7", "--quiet"]
        with Proc("offboard", args, tmp, "service", timeout_s=400) as svc:
            code = svc.wait()
        summary = json.loads((tmp / "run" / "summary.json").read_text())
        wait_for(lambda: col.last("ssnn/position")[1] is not None, 5.0)
        yield code, summary, col, svc, tmp / "run"
    finally:
        col.close()


def test_torque_mode_reproduces_the_offline_run(torque_flight, cfg):
    code, s, _, svc, run = torque_flight
    assert code == 0, svc.stderr[-3000:]
    assert s["ran_to_end"] and not s["nonfinite"]
    assert s["output"] == "torque" and s["autopilot"] == "px4" and s["lockstep"] is True
    assert s["envelope_violations"] == 0
    offline = run_simulation(cfg, "ssnn-appc", progress=False)
    t = offline.time_s
    e = np.linalg.norm(offline.position_error_m, axis=1)
    for lo, hi in ((10, 30), (40, 60)):
        ref = float(np.sqrt(np.mean(e[(t >= lo) & (t < hi)] ** 2)))
        got = s["rms_position_m"][f"{lo}-{hi}"]
        assert abs(got - ref) <= 0.10 * ref, (lo, hi, got, ref)
    assert s["setpoints_sent"] >= 60000 and s["state_messages"] >= 120000
    # lockstep has no delay in vehicle time: nothing predicted, so the default compensation flies these numbers
    lat = s["latency"]
    assert lat["compensation"] == "lockstep" and lat["steps_predicted"] == 0 and lat["timesync_sent"] == 0
    assert s["sim_s"] == pytest.approx(60.0, abs=0.002)
    assert (run / "flight.tlog").stat().st_size > 1_000_000
    assert (run / "controller.csv").exists()


def test_tlog_is_readable_by_pymavlink(torque_flight):
    from pymavlink import mavutil

    run = torque_flight[4]
    log = mavutil.mavlink_connection(str(run / "flight.tlog"))
    seen = set()
    for _ in range(20000):
        m = log.recv_match()
        if m is None:
            break
        seen.add(m.get_type())
    assert {"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "SET_ACTUATOR_CONTROL_TARGET", "COMMAND_ACK"} <= seen


def test_zenoh_topics_agree_with_the_summary(torque_flight):
    _, s, col, _, _ = torque_flight
    keys = [k for k, _ in col.samples]
    for topic in ("telemetry", "envelope", "ssnn/position", "ssnn/attitude", "setpoint"):
        # published through the flight, not once (how many times is the wall time's: 50 Hz of it)
        assert keys.count(f"ssnn_appc/uav7/{topic}") >= 2, topic
    _, pos = col.last("ssnn/position")
    _, att = col.last("ssnn/attitude")
    assert pos["neurons"] == s["neurons"]["position"]["final"]
    assert att["neurons"] == s["neurons"]["attitude"]["final"]
    assert pos["splits"] == s["neurons"]["position"]["splits"] and pos["prunes"] == s["neurons"]["position"]["prunes"]
    _, tel = col.last("telemetry")
    np.testing.assert_allclose(tel["position_error_m"], s["final_error"]["position_m"], atol=1e-9)
    np.testing.assert_allclose(tel["attitude_error_rad"], s["final_error"]["attitude_rad"], atol=1e-9)
    assert tel["time_s"] == pytest.approx(s["final_error"]["time_s"])
    _, env = col.last("envelope")
    assert set(env["axes"]) == {"x", "y", "z", "phi", "theta", "psi"}
    assert sum(a["violations"] for a in env["axes"].values()) == s["envelope_violations"]
    assert all(math.isfinite(a["rho"]) and a["lower"] == -a["rho"] for a in env["axes"].values())
    _, sp = col.last("setpoint")
    assert sp["mode"] == "torque" and 0.0 <= sp["thrust"] <= 1.0
    _, link = col.last("link")
    assert link["compensation"] == "lockstep" and link["horizon_ms"] == 0.0 and link["rtt_ms"] == -1.0
    _, tuning = col.last("tuning")  # [tuning] auto is off in paper.toml (and fits only the attitude output)
    assert tuning["auto"] is False and tuning["fits_tried"] == 0 and s.get("tuning") is None
    assert any("alive" in k for k, _ in col.alive)


def test_vehicle_gone_is_reported(tmp_path):
    """The vehicle goes away mid-flight: the service says it is lost and exits non-zero, keeping the run."""
    port = free_port()
    with Proc("simbridge", ["--udp", port, "--timeout", 120], tmp_path, "sim") as sim:
        args = ["--udp", port, "--output", "torque", "--duration", 30, "--out", tmp_path / "run", "--no-zenoh"]
        with Proc("offboard", args, tmp_path, "service", timeout_s=120) as svc:
            assert wait_for(lambda: "armed and in OFFBOARD" in svc.stderr, 40.0), svc.stderr
            wait_for(lambda: False, 1.0)  # fly a second in real time
            sim.kill()
            code = svc.wait(60)
    assert code == 2
    assert "lost" in svc.stderr
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert not s["ran_to_end"] and "lost" in s["stop_reason"]


def test_no_vehicle_is_a_clear_error(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(PAPER.read_text().replace("connect_timeout_s = 20.0", "connect_timeout_s = 1.0"))
    with Proc("offboard", ["--udp", free_port(), "--config", cfg, "--no-zenoh", "--out", tmp_path / "r"], tmp_path,
              "service", timeout_s=60) as svc:
        code = svc.wait(60)
    assert code == 2 and "no vehicle HEARTBEAT" in svc.stderr


@pytest.mark.parametrize("personality, output", [("px4", "attitude"), ("px4", "rates"), ("ardupilot", "attitude")])
def test_attitude_and_rates_outputs_track(tmp_path, personality, output):
    args = ["--sim", "--lockstep", "--personality", personality, "--udp", free_port(), "--output", output,
            "--out", tmp_path / "run", "--no-zenoh", "--quiet"]
    with Proc("offboard", args, tmp_path, "service", timeout_s=400) as svc:
        code = svc.wait()
    assert code == 0, svc.stderr[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["ran_to_end"] and not s["nonfinite"] and s["output"] == output and s["autopilot"] == personality
    assert s["rms_position_m"]["10-30"] <= 0.1 and s["rms_position_m"]["40-60"] <= 0.1
    assert s["sim_s"] == pytest.approx(60.0, abs=0.002)


def _mav(port_out: int, sysid: int = 200, key: bytes | None = None):
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port_out}", source_system=sysid, source_component=190)
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    return conn


def test_signing_both_sides_and_an_unsigned_intruder(tmp_path):
    key = bytes(range(32))
    (tmp_path / "key").write_bytes(key)
    port, sim_port = free_port(), free_port()
    stats = tmp_path / "stats.json"
    sim_args = ["--udp", port, "--bind", f"127.0.0.1:{sim_port}", "--lockstep", "--signing-key", tmp_path / "key",
                "--timeout", 200, "--stats", stats]
    with Proc("simbridge", sim_args, tmp_path, "sim") as sim:
        args = ["--udp", port, "--lockstep", "--output", "torque", "--duration", 5, "--signing-key", tmp_path / "key",
                "--out", tmp_path / "run", "--no-zenoh"]
        with Proc("offboard", args, tmp_path, "service", timeout_s=200) as svc:
            assert wait_for(lambda: "armed and in OFFBOARD" in svc.stderr, 60.0), svc.stderr
            intruder = _mav(sim_port)
            from pymavlink import mavutil

            M = mavutil.mavlink
            spoof = _mav(port, sysid=1)  # pretends to be the vehicle, unsigned, towards the service
            for _ in range(20):  # unsigned disarm, mode changes and full-thrust setpoints: all must be ignored
                intruder.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
                intruder.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0)
                intruder.mav.set_actuator_control_target_send(0, 0, 1, 1, [1, 1, 1, 1, 0, 0, 0, 0])
                spoof.mav.attitude_send(0, 3.0, 1.0, 0.0, 0.0, 0.0, 0.0)
                spoof.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0)
            code = svc.wait(200)
            intruder.close()
            spoof.close()
        sim.interrupt()
        sim.wait(30)
    assert code == 0, svc.stderr[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["ran_to_end"] and s["envelope_violations"] == 0 and s["offboard_reentries"] == 0
    # the spoofer is not at the vehicle's address: its datagrams are dropped before any parsing (issue 10)
    assert s["link"]["foreign_datagrams"] >= 40, "the service ignored the unsigned spoofed vehicle messages"
    st = json.loads(stats.read_text())
    assert st["signature_rejected"] >= 60, st
    assert st["setpoints_accepted"] >= 5000


def _forged_vehicle_frames(wrong_key: bytes, years_ahead: float = 10.0) -> list[bytes]:
    """Frames that claim to be simbridge's vehicle (sysid 1, compid 1, link_id 0), signed with a wrong key and a
    signing timestamp far in the future. Stock pymavlink stores that timestamp for the stream before it checks the
    HMAC: every genuine frame of the stream after it would look like a replay, and the vehicle would fall silent."""
    from offboard.mavlink.protocol import M
    from offboard.mavlink.signing import signing_timestamp_now

    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key = wrong_key
    mav.signing.timestamp = signing_timestamp_now() + int(years_ahead * 365 * 86400 * 100_000)  # 10 us units
    mav.signing.link_id = 0
    mav.signing.sign_outgoing = True
    return [mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(mav),
            mav.attitude_encode(0, 3.0, 1.0, 0.0, 0.0, 0.0, 0.0).pack(mav)]


def test_a_forged_far_future_signature_does_not_silence_the_vehicle(tmp_path):
    """Frames forged as the vehicle's, with a wrong key and a timestamp 10 years ahead, are refused and change
    nothing, and the signed flight goes on to its end. From another address they are dropped unparsed (the vehicle is
    pinned); from the vehicle's own address the HMAC-first check refuses them (offboard.mavlink.signing.harden,
    test_service_link.py::test_forged_frames_from_the_vehicle_address_change_nothing)."""
    key = bytes(range(32))
    (tmp_path / "key").write_bytes(key)
    port = free_port()
    frames = _forged_vehicle_frames(bytes(reversed(key)))
    with Proc("simbridge", ["--udp", port, "--lockstep", "--signing-key", tmp_path / "key", "--timeout", 200],
              tmp_path, "sim") as sim:
        args = ["--udp", port, "--lockstep", "--output", "torque", "--duration", 8, "--signing-key", tmp_path / "key",
                "--out", tmp_path / "run", "--no-zenoh"]
        with Proc("offboard", args, tmp_path, "service", timeout_s=200) as svc:
            assert wait_for(lambda: "armed and in OFFBOARD" in svc.stderr, 60.0), svc.stderr
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as forger:
                for _ in range(5):
                    for frame in frames:
                        forger.sendto(frame, ("127.0.0.1", port))
            code = svc.wait(200)
        sim.interrupt()
        sim.wait(30)
    assert code == 0, svc.stderr[-3000:]
    assert "lost" not in svc.stderr
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["ran_to_end"] and not s["nonfinite"] and s["stop_reason"] == ""
    assert s["sim_s"] == pytest.approx(8.0, abs=0.002)
    assert s["link"]["foreign_datagrams"] >= len(frames) * 5, "every forged frame was refused"
    # the vehicle's state kept flowing: in lockstep it answers every setpoint with ATTITUDE + LOCAL_POSITION_NED
    assert s["state_messages_rejected"] == 0 and s["lockstep_resends"] == 0
    assert s["state_messages"] == 2 * s["setpoints_sent"] and s["setpoints_sent"] >= 8000 + 1000


def test_service_death_sends_the_vehicle_to_hold(tmp_path):
    """Real time: kill -9 the service mid-flight; simbridge leaves OFFBOARD for hold within COM_OF_LOSS_T."""
    import time as _time

    from pymavlink import mavutil

    from offboard.mavlink.protocol import PX4Mode, px4_unpack

    PX4_LOITER, PX4_OFFBOARD = PX4Mode.AUTO_LOITER.main_sub, PX4Mode.OFFBOARD.main_sub

    port = free_port()
    with Proc("simbridge", ["--udp", port, "--timeout", 120], tmp_path, "sim"):
        args = ["--udp", port, "--output", "torque", "--duration", 30, "--out", tmp_path / "run", "--no-zenoh"]
        with Proc("offboard", args, tmp_path, "service", timeout_s=120) as svc:
            assert wait_for(lambda: "armed and in OFFBOARD" in svc.stderr, 40.0), svc.stderr
            _time.sleep(1.0)
            svc.kill()
            svc.wait(10)
            killed = _time.monotonic()
        # the service's port is free again: listen there as the vehicle's GCS would
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250)
        try:
            modes = []
            while _time.monotonic() - killed < 5.0:
                hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                if hb is not None:
                    modes.append((_time.monotonic() - killed, px4_unpack(hb.custom_mode)))
                    if modes[-1][1] == PX4_LOITER:
                        break
        finally:
            conn.close()
    assert modes and modes[-1][1] == PX4_LOITER, modes
    assert modes[-1][0] <= 1.0 + 1.2 + 0.2, "COM_OF_LOSS_T (1 s) plus at most one heartbeat period, plus margin"
    assert modes[-1][0] >= 0.9, "not before COM_OF_LOSS_T: the hold is the offboard-loss failsafe"
    assert all(m == PX4_OFFBOARD for _, m in modes[:-1]), "in OFFBOARD until then"


def test_two_vehicles_one_router_one_dashboard(tmp_path):
    tcp = free_port(socket.SOCK_STREAM)
    client = zenoh_client_config(tmp_path, tcp)
    watch = ["watch", "--router", "--connect", f"tcp/127.0.0.1:{tcp}", "--duration", 40, "--once"]
    with Proc("offboard", watch, tmp_path, "watch", timeout_s=120) as dash:
        def listening():
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as c:
                return c.connect_ex(("127.0.0.1", tcp)) == 0

        assert wait_for(listening, 30.0), dash.stderr
        procs = []
        for sysid in (1, 2):
            args = ["--sim", "--lockstep", "--udp", free_port(), "--sysid", sysid, "--output", "torque", "--duration",
                    8, "--zenoh-config", client, "--out", tmp_path / f"run{sysid}", "--quiet"]
            procs.append(Proc("offboard", args, tmp_path, f"service{sysid}", timeout_s=120).__enter__())
        try:
            codes = [p.wait(120) for p in procs]
        finally:
            for p in procs:
                p.__exit__(None, None, None)
        dash.interrupt()
        # (once, in CI under load, the dashboard had not ended 30 s after its SIGINT; it ends by its own
        # --duration 40 at the latest, and then prints its table too: wait past that)
        dash.wait(60)
    assert codes == [0, 0], [p.stderr[-2000:] for p in procs]
    table = dash.stdout
    assert "vehicle1" in table and "vehicle2" in table, table


def test_report_works_on_a_flight_run(torque_flight, tmp_path):
    import subprocess
    import sys

    run = torque_flight[4]
    proc = subprocess.run([sys.executable, "-m", "offboard", "report", str(run), "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert len(list(tmp_path.glob("fig*.png"))) >= 8


def test_ctrl_c_leaves_offboard_cleanly(tmp_path):
    port = free_port()
    with Proc("simbridge", ["--udp", port, "--lockstep", "--timeout", 120], tmp_path, "sim") as sim:
        args = ["--udp", port, "--lockstep", "--output", "torque", "--duration", 60, "--out", tmp_path / "run",
                "--no-zenoh"]
        with Proc("offboard", args, tmp_path, "service", timeout_s=120) as svc:
            assert wait_for(lambda: "t=  5.00s" in svc.stderr, 60.0), svc.stderr
            svc.interrupt()
            code = svc.wait(60)
        assert wait_for(lambda: "OFFBOARD -> AUTO_LOITER" in sim.stderr, 10.0), sim.stderr[-2000:]
    assert code == 1
    assert "requested hold" in svc.stderr
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert not s["ran_to_end"] and s["stop_reason"] == "stopped by user" and s["sim_s"] >= 5.0


def test_reentering_offboard_resets_the_controller(tmp_path):
    """Real time: a GCS switches the vehicle to hold and back; the service pauses, then resets its controller and
    re-joins the mission where it was left (issue 23: the reference clock runs on; tests/test_trust_reentry.py)."""
    from pymavlink import mavutil

    M = mavutil.mavlink
    port, sim_port = free_port(), free_port()
    with Proc("simbridge", ["--udp", port, "--bind", f"127.0.0.1:{sim_port}", "--timeout", 120], tmp_path, "sim"):
        args = ["--udp", port, "--output", "torque", "--duration", 6, "--out", tmp_path / "run", "--no-zenoh"]
        with Proc("offboard", args, tmp_path, "service", timeout_s=120) as svc:
            assert wait_for(lambda: "armed and in OFFBOARD" in svc.stderr, 40.0), svc.stderr
            gcs = _mav(sim_port, sysid=250)
            wait_for(lambda: False, 1.0)
            gcs.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0)  # AUTO/LOITER
            assert wait_for(lambda: "left offboard" in svc.stderr, 5.0), svc.stderr
            wait_for(lambda: False, 1.5)
            gcs.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)  # OFFBOARD
            assert wait_for(lambda: "re-entered offboard" in svc.stderr, 5.0), svc.stderr
            code = svc.wait(60)
            gcs.close()
    assert code == 0, svc.stderr[-2000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["offboard_reentries"] == 1
    from offboard.report import load_run

    cols, _ = load_run(tmp_path / "run")
    t = cols["t_s"]
    assert np.all(np.diff(t) > 0), "the reference clock runs on across the re-entry"
    rejoin = s["offboard_rejoins"][0]
    assert rejoin["accepted"] and s["mission_delay_s"] > 0, s["offboard_rejoins"]
    after = int(np.searchsorted(t, rejoin["reentered_s"]))
    # (rho_0 = 4 at the reset; the first row after it may come a few tenths of a second later in real time: the
    # re-join's check against the limits runs between two steps)
    assert cols["rho_x"][after] > cols["rho_x"][after - 1] + 0.5, "the envelope restarted from rho_0 (reset)"
    assert cols["neurons_pos"][after] <= 22, "the network restarted from its 21 initial neurons"
