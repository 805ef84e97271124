"""Missions over MAVLink (issue 8): the service flies a built-in mission from the ground, hands the vehicle to the
autopilot's LAND at its land marker and sees it disarm; live Zenoh commands from another process move it, and an
out-of-fence one is refused with its reason while the flight goes on."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest

from service_procs import Proc, ZenohCollector, free_port, wait_for, zenoh_client_config


def test_figure8_from_the_ground_ends_in_land_and_disarm(tmp_path):
    args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--mission", "figure8",
            "--duration", 90, "--out", tmp_path / "run", "--no-zenoh"]
    with Proc("offboard", args, tmp_path, "service", timeout_s=400) as svc:
        code = svc.wait()
    err = svc.stderr
    assert code == 0, err[-3000:]
    assert "mission figure8 reached land" in err and "requested LAND" in err, err[-2000:]
    assert "landed and disarmed" in err
    # its length said as the mission's (53.7 s), not --duration's, at entry and on every progress line
    assert "flying 53.7 s (the mission's end; at most 90 s)" in err, err[-2000:]
    progress = [line for line in err.splitlines() if "wall=" in line and line.startswith("[offboard] t=")]
    assert progress and all("s / 53.7s" in line for line in progress), progress
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["ran_to_end"] and not s["nonfinite"] and s["envelope_violations"] == 0
    assert 50.0 < s["sim_s"] < 60.0, "flown to the land marker (53.7 s), not to --duration"
    assert s["rms_position_m"]["10-30"] < 0.1 and s["rms_position_m"]["40-60"] < 0.1


def _query(session, key: str, payload: dict, timeout_s: float = 5.0) -> dict:
    replies = list(session.get(key, payload=json.dumps(payload).encode(), timeout=timeout_s))
    assert len(replies) == 1, replies
    assert replies[0].ok is not None, replies[0].err
    return json.loads(replies[0].ok.payload.to_bytes())


def test_zenoh_goto_moves_the_vehicle_and_a_fence_breach_is_refused(tmp_path):
    tcp = free_port(socket.SOCK_STREAM)
    router = ZenohCollector(tcp)
    try:
        args = ["--sim", "--lockstep", "--udp", free_port(), "--output", "torque", "--mission", "hover",
                "--duration", 20, "--out", tmp_path / "run", "--zenoh-config", zenoh_client_config(tmp_path, tcp),
                "--vehicle", "uav3", "--accept-commands"]
        with Proc("offboard", args, tmp_path, "service", timeout_s=300) as svc:
            assert wait_for(lambda: "t=  5.00s" in svc.stderr, 120.0), svc.stderr[-2000:]
            base = "ssnn_appc/uav3/cmd"
            far = _query(router.session, f"{base}/goto", {"position_m": [500.0, 0.0, 2.5]})
            bad = _query(router.session, f"{base}/goto", {"position_m": [1.0, "x", 2.0]})
            ok = _query(router.session, f"{base}/goto", {"position_m": [3.0, -2.0, 4.0]})
            code = svc.wait()
    finally:
        router.close()
    assert code == 0, svc.stderr[-3000:]
    assert far == {"command": "goto", "accepted": False, "reason": far["reason"]} and "geofence" in far["reason"]
    assert not bad["accepted"] and "three finite numbers" in bad["reason"]
    assert ok == {"command": "goto", "accepted": True}
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["ran_to_end"] and s["sim_s"] > 19.0, "the refused commands did not end the flight"
    from offboard.report import load_run

    cols, _ = load_run(tmp_path / "run")
    start = np.array([cols["pos_x"][0], cols["pos_y"][0], cols["pos_z"][0]])
    end = np.array([cols["pos_x"][-1], cols["pos_y"][-1], cols["pos_z"][-1]])
    np.testing.assert_allclose(end - start, [3.0, -2.0, 4.0], atol=0.15)  # it went where it was told


def test_a_forced_loss_in_real_time_ends_in_a_hand_over_to_hold(tmp_path):
    """Real time, supervisor on: the disturbance jumps to 5x (65)'s at t = 6 s; the supervisor hands the vehicle back
    to the autopilot instead of chasing it, the vehicle ends in hold, and every setpoint sent was sane."""
    from pymavlink import mavutil

    sets = ["supervisor.enabled=true", "supervisor.arm_after_s=2", "disturbance.jump_scale=5", "disturbance.jump_s=6"]
    args = ["--sim", "--udp", free_port(), "--output", "attitude", "--duration", 20, "--out", tmp_path / "run",
            "--no-zenoh"] + [a for kv in sets for a in ("--set", kv)]
    with Proc("offboard", args, tmp_path, "service", timeout_s=200) as svc:
        code = svc.wait()
    err = svc.stderr
    assert code == 1, err[-3000:]
    assert "supervisor hands the vehicle over" in err and "requested hold" in err, err[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["outcome"] == "handed_over" and s["handover_reason"], s.get("outcome")
    assert 6.0 <= s["handed_over_at_s"] <= 15.0, "after the jump, not before"
    log = mavutil.mavlink_connection(str(tmp_path / "run" / "flight.tlog"))
    sent, modes = [], []
    for _ in range(2_000_000):
        m = log.recv_match()
        if m is None:
            break
        if m.get_type() == "SET_ATTITUDE_TARGET":
            sent.append((list(m.q), m.thrust))
        elif m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1:
            modes.append(m.custom_mode)
    assert sent, "setpoints were logged"
    for q, thrust in sent:
        assert all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-3 and 0.0 <= thrust <= 1.0
    from offboard.mavlink.protocol import PX4Mode

    assert modes and modes[-1] == PX4Mode.AUTO_LOITER, "the vehicle ended in hold"


@pytest.mark.parametrize("hold", ["brake", "loiter"])
def test_ardupilot_hands_over_to_its_hold(tmp_path, hold):
    """The ArduPilot personality's hold is ``[service] ardupilot_hold``: BRAKE by default (it needs no pilot;
    LOITER and ALT_HOLD fly a throttle stick nobody holds), LOITER by choice. A forced loss in lockstep ends with
    that hold asked for and accepted, and the vehicle's last HEARTBEAT in it."""
    sets = ["supervisor.enabled=true", "supervisor.arm_after_s=2", "disturbance.jump_scale=5", "disturbance.jump_s=6"]
    sets += [] if hold == "brake" else [f"service.ardupilot_hold={hold}"]  # (brake: the default)
    args = ["--sim", "--lockstep", "--personality", "ardupilot", "--udp", free_port(), "--output", "attitude",
            "--duration", 20, "--out", tmp_path / "run", "--no-zenoh"] + [a for kv in sets for a in ("--set", kv)]
    with Proc("offboard", args, tmp_path, "service", timeout_s=200) as svc:
        code = svc.wait()
    err = svc.stderr
    assert code == 1, err[-3000:]
    assert f"requested hold ({hold.upper()}): result 0" in err, err[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["outcome"] == "handed_over" and 6.0 <= s["handed_over_at_s"] <= 15.0
    from pymavlink import mavutil

    from offboard.mavlink.protocol import CopterMode

    modes = []
    tlog = mavutil.mavlink_connection(str(tmp_path / "run" / "flight.tlog"), dialect="ardupilotmega")
    for _ in range(1_000_000):
        m = tlog.recv_match(type="HEARTBEAT")
        if m is None:
            break
        if m.get_srcSystem() == 1:
            modes.append(m.custom_mode)
    assert modes and modes[-1] == CopterMode[hold.upper()], modes[-5:]
