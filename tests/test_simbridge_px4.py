"""simbridge, personality px4, driven over loopback by plain pymavlink as an outside program would (issue 3).

Each test starts its own ``python -m simbridge`` on a free loopback port (``SimbridgeProcess``) and ends it by its
PID. Pass/fail never depends on machine speed (the lockstep wall time of 10 s of flight is a figure of
bench/bench_lockstep_hover.py); timing checks in real-time mode use the vehicle's own clock (time_boot_ms).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from simbridge.testing import SimbridgeProcess  # sets MAVLINK20 before pymavlink is imported

from pymavlink import mavutil  # noqa: E402

from lockstep_hover import G, MASS, TMAX, fly_hover, q_ned  # noqa: E402
from offboard.model import frames
from offboard.model.plant import PlantParams, QuadrotorPlant
from offboard.model.scenario import PaperDisturbance, initial_state

M = mavutil.mavlink
LOITER = (4 << 16) | (3 << 24)
LAND = (4 << 16) | (6 << 24)
OFFBOARD = 6 << 16


def attitude_sp(sb, q, thrust, type_mask=7, target=(1, 1)):
    sb.conn.mav.set_attitude_target_send(0, target[0], target[1], type_mask, q, 0.0, 0.0, 0.0, thrust)


def heartbeat_with(sb, mode, timeout=5.0):
    return sb.recv("HEARTBEAT", timeout, condition=lambda m: m.custom_mode == mode)


# ------------------------------------------------------------------------------------- connection and telemetry

def test_discovered_by_heartbeat_and_telemetry_is_the_plant_state(cfg):
    with SimbridgeProcess(["--no-disturbance"]) as sb:
        hb = sb.heartbeat
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
        assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == LOITER and hb.system_status == M.MAV_STATE_STANDBY
        assert mavutil.mode_string_v10(hb) == "LOITER"  # pymavlink's own PX4 decoding agrees with the packing
        msgs = sb.collect(1.5, {"ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "SYS_STATUS",
                                "EXTENDED_SYS_STATE", "ATTITUDE_TARGET", "HEARTBEAT"})
        by = {}
        for m in msgs:
            by.setdefault(m.get_type(), []).append(m)
        for name in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "SYS_STATUS", "EXTENDED_SYS_STATE",
                     "ATTITUDE_TARGET"):
            assert name in by, f"no {name} in 1.5 s"
        # >= 50 Hz on the vehicle's clock: messages per second of time_boot_ms
        for name in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"):
            t = [m.time_boot_ms for m in by[name]]
            span_s = (t[-1] - t[0]) / 1000.0
            assert span_s > 0.2
            assert (len(t) - 1) / span_s >= 49.0, f"{name} at {(len(t) - 1) / span_s:.1f} Hz"
        # the state decodes back to the scenario's initial state p(0) = [7, 1, 0], Theta(0) = [0, 0, -pi/4]
        x0 = initial_state(cfg.scenario)
        lpn, att, attq = by["LOCAL_POSITION_NED"][-1], by["ATTITUDE"][-1], by["ATTITUDE_QUATERNION"][-1]
        assert np.allclose(frames.ned_to_enu([lpn.x, lpn.y, lpn.z]), x0[0:3], atol=1e-6)
        assert np.allclose(frames.ned_euler_to_paper_euler([att.roll, att.pitch, att.yaw]), x0[6:9], atol=1e-6)
        assert np.allclose(frames.ned_quaternion_to_paper_euler([attq.q1, attq.q2, attq.q3, attq.q4]), x0[6:9],
                           atol=1e-6)
        sys_status = by["SYS_STATUS"][-1]
        assert sys_status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK  # armable in Hold
        assert by["EXTENDED_SYS_STATE"][-1].landed_state == M.MAV_LANDED_STATE_ON_GROUND
        # requests: HOME_POSITION, AUTOPILOT_VERSION, TIMESYNC
        ack = sb.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        assert ack.result == M.MAV_RESULT_ACCEPTED and ack.target_system == 255
        home = sb.recv("HOME_POSITION", 2.0)
        assert home is not None and (home.x, home.y, home.z) == pytest.approx((1.0, 7.0, 0.0), abs=1e-5)
        assert sb.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == M.MAV_RESULT_ACCEPTED
        ver = sb.recv("AUTOPILOT_VERSION", 2.0)
        assert ver is not None and ver.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert sb.command(M.MAV_CMD_REQUEST_MESSAGE, 9999).result == M.MAV_RESULT_UNSUPPORTED
        sb.conn.mav.timesync_send(0, 123456789)
        ts = sb.recv("TIMESYNC", 2.0, condition=lambda m: m.ts1 == 123456789)
        assert ts is not None and ts.tc1 > 0
        # SET_MESSAGE_INTERVAL: LOCAL_POSITION_NED down to 10 Hz, on the vehicle's clock
        assert sb.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 32, 100000).result == M.MAV_RESULT_ACCEPTED
        sb.recv("LOCAL_POSITION_NED", 1.0)
        t = [m.time_boot_ms for m in sb.collect(1.0, {"LOCAL_POSITION_NED"})]
        assert len(t) >= 3 and all(abs((b - a) - 100) <= 1 for a, b in zip(t, t[1:]))


# ----------------------------------------------------------------------------------------- commands and modes

def test_commands_arm_refusals_and_offboard_needs_a_setpoint_stream():
    with SimbridgeProcess(["--no-disturbance"]) as sb:
        acks = []

        def cmd(*a, **kw):
            ack = sb.command(*a, **kw)
            acks.append(ack)
            return ack

        # OFFBOARD without a setpoint stream: TEMPORARILY_REJECTED, said in STATUSTEXT
        assert cmd(M.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == M.MAV_RESULT_TEMPORARILY_REJECTED
        assert sb.statustexts("Switching to Offboard is currently not possible")
        # arming: bad param1 -> UNSUPPORTED; arm -> ACCEPTED (twice: already armed is ACCEPTED too)
        assert cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 2.0).result == M.MAV_RESULT_UNSUPPORTED
        assert cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, math.nan).result == M.MAV_RESULT_ACCEPTED
        assert sb.recv("HEARTBEAT", 3.0, condition=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) is not None
        assert cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == M.MAV_RESULT_ACCEPTED
        assert cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 0.0).result == M.MAV_RESULT_ACCEPTED
        # AUTO/LAND prevents arming: refused as PX4 does, prearm bit cleared in SYS_STATUS
        assert cmd(M.MAV_CMD_DO_SET_MODE, 29, 4, 6).result == M.MAV_RESULT_ACCEPTED
        assert heartbeat_with(sb, LAND) is not None
        assert cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).result == M.MAV_RESULT_TEMPORARILY_REJECTED
        assert sb.statustexts("Arming denied")
        st = sb.recv("SYS_STATUS", 3.0)
        assert not st.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
        # manual modes need stick input simbridge does not have; unsupported auto sub modes; mission without a mission
        assert cmd(M.MAV_CMD_DO_SET_MODE, 29, 3, 0).result == M.MAV_RESULT_TEMPORARILY_REJECTED
        assert cmd(M.MAV_CMD_DO_SET_MODE, 29, 4, 77).result == M.MAV_RESULT_TEMPORARILY_REJECTED
        assert cmd(M.MAV_CMD_DO_SET_MODE, 29, 4, 3).result == M.MAV_RESULT_ACCEPTED
        assert heartbeat_with(sb, LOITER) is not None
        # DENIED and UNSUPPORTED as PX4 gives them
        assert cmd(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, math.nan, math.nan, math.nan).result == M.MAV_RESULT_DENIED
        assert cmd(M.MAV_CMD_DO_FLIGHTTERMINATION, 1.0).result == M.MAV_RESULT_DENIED  # not armed
        assert cmd(31337).result == M.MAV_RESULT_UNSUPPORTED
        # commands for another system or component are ignored: no ACK, no effect
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=(2, 1), timeout=0.7) is None
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=(1, 99), timeout=0.7) is None
        hb = sb.recv("HEARTBEAT", 3.0)
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        # SET_MODE (packed custom_mode) works too, without an ACK of its own
        sb.conn.mav.set_mode_send(1, 1, LAND)
        assert heartbeat_with(sb, LAND) is not None
        sb.conn.mav.set_mode_send(1, 1, LOITER)
        assert heartbeat_with(sb, LOITER) is not None
        # with a setpoint stream OFFBOARD is accepted
        for _ in range(5):
            attitude_sp(sb, q_ned(), 0.0)
            time.sleep(0.02)
        assert cmd(M.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == M.MAV_RESULT_ACCEPTED
        hb = heartbeat_with(sb, OFFBOARD)
        assert hb is not None and mavutil.mode_string_v10(hb) == "OFFBOARD"
        # exactly one ACK per COMMAND_LONG: nothing extra arrives
        assert all(a is not None for a in acks)
        extra = sb.collect(0.5, {"COMMAND_ACK"})
        assert extra == []


def test_offboard_loss_drops_to_hold_within_com_of_loss_t():
    """Real time: hover on attitude setpoints at 50 Hz, stop; Hold within COM_OF_LOSS_T + 0.2 s of sim time."""
    with SimbridgeProcess(["--no-disturbance"]) as sb:
        yaw = sb.recv("ATTITUDE", 3.0).yaw

        def hover_sp(lpn, z_target=1.5):
            z, vz = -lpn.z, -lpn.vz
            thrust = MASS * (G + 3.0 * (z_target - z) - 2.5 * vz) / TMAX
            attitude_sp(sb, q_ned(0, 0, yaw), min(max(thrust, 0.0), 1.0))

        for _ in range(3):
            attitude_sp(sb, q_ned(0, 0, yaw), 0.0)
            time.sleep(0.02)
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert sb.command(M.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == M.MAV_RESULT_ACCEPTED
        lpn = None
        t_start = None
        for _ in range(5000):  # climb for 3 s of sim time, setpoint per LOCAL_POSITION_NED (50 Hz)
            lpn = sb.recv("LOCAL_POSITION_NED", 2.0)
            assert lpn is not None
            t_start = lpn.time_boot_ms if t_start is None else t_start
            hover_sp(lpn)
            if lpn.time_boot_ms - t_start >= 3000:
                break
        assert -lpn.z > 1.0, "did not lift"
        # the last setpoint on the newest state queued: a loop that fell behind the stream (this process held off the
        # CPU on a loaded host) reads old states, and COM_OF_LOSS_T counts from the vehicle's clock at the last
        # setpoint, not from the state it answered (a CI run measured 1.54 s so, with the loss itself on time)
        for _ in range(10000):  # (bounded: the queue holds at most a few seconds of the stream)
            m = sb.conn.recv_match(type="LOCAL_POSITION_NED", blocking=False)
            if m is None:
                break
            lpn = m
        hover_sp(lpn)
        t_stop = lpn.time_boot_ms  # the last setpoint went out after this state
        hb = heartbeat_with(sb, LOITER, timeout=5.0)
        assert hb is not None, "no Hold after setpoints stopped"
        after = sb.recv("LOCAL_POSITION_NED", 2.0)
        dt_s = (after.time_boot_ms - t_stop) / 1000.0
        assert 0.95 <= dt_s <= 1.0 + 0.2, f"offboard loss detected after {dt_s:.3f} s"
        assert hb.system_status == M.MAV_STATE_CRITICAL and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert sb.statustexts("offboard signal lost")
        # Hold holds: altitude stays put over the next second of sim time
        z_hold = -after.z
        zs = [-m.z for m in sb.collect(1.2, {"LOCAL_POSITION_NED"})]
        assert zs and max(abs(z - z_hold) for z in zs) < 0.3


# -------------------------------------------------------------------------------------------------- setpoints

def test_lockstep_attitude_stream_lifts_levels_and_holds():
    """10 s of flight under a hover controller written in the test (tests/lockstep_hover.py), in lockstep: every
    frame answered, the vehicle's clock at exactly 10 s, and the vehicle did what it was told. How much wall time
    that took is bench/bench_lockstep_hover.py's figure, not a pass/fail."""
    with SimbridgeProcess(["--lockstep", "--no-disturbance"]) as sb:
        flight = fly_hover(sb)
        assert flight.flown_ms == 10000
        a4, l4 = flight.snapshots[4.0]
        assert abs(-l4.z - 2.0) < 0.2 and abs(a4.roll) < 0.01          # lifted to 2 m, level
        a59, _ = flight.snapshots[5.9]
        assert abs(a59.roll - 0.2) < 0.01                                 # tracks the 0.2 rad roll setpoint
        a10, l10 = flight.snapshots[10.0]
        assert abs(a10.roll) < 0.01 and abs(a10.pitch) < 0.01            # levelled again
        assert abs(-l10.z - 2.0) < 0.1 and abs(l10.vz) < 0.1              # holding altitude
        assert abs(math.remainder(a10.yaw - flight.yaw0_rad, 2 * math.pi)) < 0.02   # and heading
        print(f"lockstep: 10 s of flight in {flight.wall_s:.2f} s of wall time")
        # the ATTITUDE_TARGET echo reports the setpoint
        at = sb.recv("ATTITUDE_TARGET", 1.0)
        assert at is None or np.allclose(at.q, q_ned(0, 0, flight.yaw0_rad), atol=1e-4)


def test_lockstep_body_rate_setpoints_are_realised():
    with SimbridgeProcess(["--lockstep", "--no-disturbance"]) as sb:
        mav = sb.conn.mav
        mav.set_attitude_target_send(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.0)
        att, lpn = sb.frame()
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert sb.command(M.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == M.MAV_RESULT_ACCEPTED
        for _ in range(1500):  # climb on rates-mode setpoints (zero rates, 0.8 thrust), then roll at 0.5 rad/s
            mav.set_attitude_target_send(0, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0, 0.8)
            att, lpn = sb.frame()
        for _ in range(400):
            mav.set_attitude_target_send(0, 1, 1, 128, [1, 0, 0, 0], 0.5, 0, 0, 0.75)
            att, lpn = sb.frame()
        assert att.rollspeed == pytest.approx(0.5, abs=0.02)
        assert abs(att.pitchspeed) < 0.02 and abs(att.yawspeed) < 0.02
        hb = sb.recv("HEARTBEAT", 3.0)
        assert hb.base_mode & M.MAV_MODE_FLAG_STABILIZE_ENABLED == 0  # PX4: rates only, attitude control off


def test_lockstep_thrust_torque_stream_moves_the_vehicle_as_the_plant_predicts(cfg):
    """SET_ACTUATOR_CONTROL_TARGET group 0 against offboard.model.plant stepped here with the same inputs, disturbance on
    with its clock started at the OFFBOARD switch; telemetry decoded through offboard.model.frames."""
    u_frd = np.array([0.02, -0.01, 0.03])
    thrust = 0.8
    with SimbridgeProcess(["--lockstep"]) as sb:
        mav = sb.conn.mav
        mav.set_actuator_control_target_send(0, 0, 1, 1, [0, 0, 0, 0, 0, 0, 0, 0])
        att, lpn = sb.frame()
        assert lpn.time_boot_ms == 1
        assert sb.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        assert sb.command(M.MAV_CMD_DO_SET_MODE, 29, 6, 0).result == M.MAV_RESULT_ACCEPTED
        frames_rx = []
        for _ in range(400):
            mav.set_actuator_control_target_send(0, 0, 1, 1, list(u_frd) + [thrust, 0, 0, 0, 0])
            frames_rx.append(sb.frame())
        assert frames_rx[-1][1].time_boot_ms == 401
    params = PlantParams.from_model(cfg.model)
    paper = PaperDisturbance(True, cfg.disturbance.jump_s)  # on the scenario clock: OFFBOARD at 1 ms
    plant = QuadrotorPlant(params, initial_state(cfg.scenario), 0.001,
                           lambda t: paper(t - 0.001) if t >= 0.001 - 1e-12 else np.zeros(6), ground=True)
    plant.step(0.0, np.zeros(3))  # the first (disarmed) period
    torque = frames.frd_to_flu(u_frd) * params.torque_max_N_m
    for k, (att, lpn) in enumerate(frames_rx):
        x = plant.step(thrust * params.thrust_max_N, torque)
        if k % 50 != 49:
            continue
        assert np.allclose([lpn.x, lpn.y, lpn.z], frames.enu_to_ned(x[0:3]), atol=1e-4)
        assert np.allclose([lpn.vx, lpn.vy, lpn.vz], frames.enu_to_ned(x[3:6]), atol=1e-4)
        rpy = frames.paper_euler_to_ned_euler(x[6:9])
        assert abs(att.roll - rpy[0]) < 1e-5 and abs(att.pitch - rpy[1]) < 1e-5
        assert abs(math.remainder(att.yaw - rpy[2], 2 * math.pi)) < 1e-5
        assert np.allclose([att.rollspeed, att.pitchspeed, att.yawspeed],
                           frames.paper_rates_to_frd_body_rates(x[6:9], x[9:12]), atol=1e-5)
    assert x[2] > 0.1 and abs(x[6]) > 0.05  # it really moved: climbed and rolled
