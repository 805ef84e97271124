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
    assert s["completed"] and not s["nonfinite"]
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
    keys = {k for k, _ in col.samples}
    for topic in ("telemetry", "envelope", "ssnn/position", "ssnn/attitude", "setpoint"):
        assert f"ssnn_appc/uav7/{topic}" in keys, topic
    assert len(col.samples) > 5 * 100, "about 50 Hz of each topic over the flight"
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
    assert not s["completed"] and "lost" in s["stop_reason"]


def test_no_vehicle_is_a_clear_error(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(PAPER.read_text().replace("connect_timeout_s = 20.0", "connect_timeout_s = 1.0"))
    with Proc("offboard", ["--udp", free_port(), "--config", cfg, "--no-zenoh", "--out", tmp_path / "r"], tmp_path,
              "service", timeout_s=60) as svc:
        code = svc.wait(60)
    assert code == 2 and "no vehicle HEARTBEAT" in svc.stderr
