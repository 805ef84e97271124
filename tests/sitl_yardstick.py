"""The autopilot's own position controller flying a mission's reference: the yardstick beside the service.

What a user gets without us: the same mission reference (``offboard.mission.start_mission``, the service's own
planner, from the vehicle's start state), sent as SET_POSITION_TARGET_LOCAL_NED (position, velocity and
acceleration, yaw and yaw rate; NED) to the autopilot's own position controller, once per LOCAL_POSITION_NED, on
the vehicle's clock:

* ArduCopter: GUIDED (mode 4), arm, MAV_CMD_NAV_TAKEOFF to the mission's first altitude (its GUIDED mode ignores
  position targets while it is landed), then the reference from the end of the mission's take-off segment, with
  the reference clock set so that its 10-30 s and 40-60 s windows are the service's;
* PX4: the reference at its start (on the ground) streamed first (OFFBOARD needs the proof of life), OFFBOARD,
  arm, and then the whole reference from the ground (PX4's position control takes off on a position setpoint).

At the mission's land marker the autopilot's LAND; then it waits for the disarm. The run folder gets what
``tests/sitl.py`` ``judge_by_truth`` reads: ``flight.tlog`` (every message, the simulator's truth among them),
``controller.csv`` (reference and estimate, paper frame) and ``summary.json`` (the reference's zero on the
vehicle's clock, the truth's anchor on the ground, the config's tracking rule).

    python tests/sitl_yardstick.py --autopilot arducopter --udp PORT --mission figure8 \
        --config configs/airframes/ardupilot_quad_autopilot.toml --out RUN
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import struct
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from offboard.mavlink.protocol import M  # noqa: E402  (MAVLink 2 before pymavlink.mavutil)

TRUTH_IDS = {"arducopter": 108, "px4": 115}  # SIM_STATE, HIL_STATE_QUATERNION (as tests/sitl.py)
STREAM_HZ = 50.0  # ATTITUDE and LOCAL_POSITION_NED, and so the setpoints (vehicle time): PX4 needs > 2 Hz
COPTER_GUIDED, COPTER_LAND = 4, 9
PX4_OFFBOARD, PX4_AUTO, PX4_LAND = 6, 4, 6  # main 6; main 4 sub 6
TAKEOFF_DONE_FRACTION = 0.95  # ArduCopter's own take-off is done at 95 % of the altitude
ACK_TIMEOUT_S = 3.0  # wall
END_SPEED_M_S = 0.05  # the truth's vertical speed over its last second below which a flight ended at rest


class Link:
    """A pymavlink connection on the vehicle's port, logging every message (tlog), tracking its clock."""

    def __init__(self, port: int, tlog: Path):
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=246, source_component=190,
                                               dialect="ardupilotmega")
        self.tlog = open(tlog, "wb")  # (pymavlink's setup_logfile does not log a UDP link)
        self.sysid, self.armed, self.custom_mode = 1, False, -1
        self.att_ms, self.lpos = -1, None
        self.keepalive = None  # called on every LOCAL_POSITION_NED while set (PX4: OFFBOARD's proof of life)

    def pump(self, timeout_s: float = 0.05):
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if msg is None:
            return None
        t = msg.get_type()
        if t != "BAD_DATA":  # tlog: 8 bytes of big-endian microseconds, then the message as it came
            self.tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())
        if t == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.sysid = msg.get_srcSystem()
            self.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            self.custom_mode = msg.custom_mode
        elif t == "ATTITUDE":
            self.att_ms = msg.time_boot_ms
        elif t == "LOCAL_POSITION_NED":
            self.lpos = msg
            if self.keepalive is not None:
                self.keepalive()
        elif t == "STATUSTEXT":
            print(f"[vehicle] {msg.text}", file=sys.stderr)
        return msg

    def wait(self, pred, timeout_s: float, what: str):
        """Pump until ``pred(msg)`` is true (wall ``timeout_s``); RuntimeError naming ``what`` otherwise."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = self.pump()
            if msg is not None and pred(msg):
                return msg
        raise RuntimeError(f"timed out after {timeout_s:g} s waiting for {what}")

    def command(self, cmd: int, *params: float, timeout_s: float = ACK_TIMEOUT_S, tries: int = 5) -> int:
        p = (list(params) + [0.0] * 7)[:7]
        for _ in range(tries):
            self.conn.mav.command_long_send(self.sysid, 1, cmd, 0, *p)
            try:
                ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout_s,
                                f"COMMAND_ACK {cmd}")
            except RuntimeError:
                continue
            if ack.result in (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_IN_PROGRESS):
                return ack.result
            time.sleep(0.5)
        raise RuntimeError(f"command {cmd} {p} refused or unanswered after {tries} tries")

    def interval(self, msg_id: int, hz: float) -> None:
        self.conn.mav.command_long_send(self.sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz,
                                        0, 0, 0, 0, 0)

    def target(self, ref) -> None:
        """The reference (paper frame: ENU, yaw from east) as a NED position target with all its terms."""
        p, v, a = ref.position_m, ref.velocity_m_s, ref.acceleration_m_s2
        yaw = math.remainder(math.pi / 2 - ref.yaw_rad, 2 * math.pi)
        self.conn.mav.set_position_target_local_ned_send(
            max(self.att_ms, 0), self.sysid, 1, M.MAV_FRAME_LOCAL_NED, 0,
            p[1], p[0], -p[2], v[1], v[0], -v[2], a[1], a[0], -a[2], yaw, -ref.yaw_rate_rad_s)

    def close(self) -> None:
        self.tlog.close()
        self.conn.close()


def paper_state(lpos, att_yaw_ned: float):
    """LOCAL_POSITION_NED -> paper position, velocity; the NED yaw -> paper yaw."""
    return ((lpos.y, lpos.x, -lpos.z), (lpos.vy, lpos.vx, -lpos.vz),
            math.remainder(math.pi / 2 - att_yaw_ned, 2 * math.pi))


def _takeoff_end_s(ref) -> float:
    """Reference time at which the mission's first segment (its take-off) ends."""
    plan = ref.plan
    return plan.segment_starts[1] if len(plan.segment_starts) > 1 else 0.0


def _prepare(link: Link, autopilot: str) -> None:
    link.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 30.0, "a HEARTBEAT")
    for mid in (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
        link.interval(mid, STREAM_HZ)
    link.interval(TRUTH_IDS[autopilot], STREAM_HZ)
    link.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED", 30.0, "LOCAL_POSITION_NED")
    link.wait(lambda m: m.get_type() == "ATTITUDE", 10.0, "ATTITUDE")


def _start_reference(link: Link, mission, cfg):
    from offboard.mission import start_mission

    att = link.wait(lambda m: m.get_type() == "ATTITUDE", 10.0, "ATTITUDE")
    pos, vel, yaw = paper_state(link.lpos, att.yaw)
    return start_mission(mission, cfg, 0.0, pos, vel, yaw), pos, link.att_ms


def _take_off(link: Link, autopilot: str, ref, ground_m) -> float:
    """Armed and ready to follow; the reference time to start from."""
    if autopilot == "arducopter":
        link.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_GUIDED)
        link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        t1 = _takeoff_end_s(ref)
        alt = float(ref.state(t1).position_m[2] - ground_m[2])
        link.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)
        link.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and -m.z - ground_m[2] >= TAKEOFF_DONE_FRACTION * alt,
                  60.0, f"ArduCopter's take-off to {alt:.2f} m")
        return t1
    start = ref.state(0.0)
    link.keepalive = lambda: link.target(start)  # (until the reference is followed: while waiting for ACKs too)
    end = time.monotonic() + 2.0  # wall: the proof of life OFFBOARD needs (> 2 Hz for a while)
    while time.monotonic() < end:
        link.pump()
    link.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_OFFBOARD)
    link.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    return 0.0


def _follow(link: Link, ref, t_from: float, rows: list, timeout_s: float) -> int:
    """Stream the reference from ``t_from`` (reference time) until its end; the reference's zero (vehicle ms)."""
    from offboard.mission.reference import _Buffer

    link.keepalive = None
    zero_ms = link.att_ms - int(round(t_from * 1000))
    buf, end_s, last_ms = _Buffer(), ref.end_time_s, None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = link.pump()
        if msg is None or msg.get_type() != "LOCAL_POSITION_NED" or msg.time_boot_ms == last_ms:
            continue
        last_ms = msg.time_boot_ms
        t = (msg.time_boot_ms - zero_ms) / 1000.0
        if t >= end_s:
            return zero_ms
        ref.sample(t, buf)
        link.target(buf)
        rows.append((t, *buf.position_m, msg.y, msg.x, -msg.z))
    raise RuntimeError(f"the reference was not flown to its end within {timeout_s:g} s wall")


def _land(link: Link, autopilot: str, timeout_s: float) -> None:
    if autopilot == "arducopter":
        link.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, COPTER_LAND)
    else:
        link.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_AUTO, PX4_LAND)
    link.wait(lambda m: not link.armed, timeout_s, "the disarm after LAND")


def settle_on_ground(autopilot: str, port: int, timeout_s: float = 120.0) -> bool:
    """After a flight: if the vehicle is still armed (a hand-over leaves it holding in the air), its LAND, then
    wait for the disarm, so that the next flight starts on the ground. True if it had to land it."""
    from tempfile import TemporaryDirectory

    with TemporaryDirectory() as d:
        link = Link(port, Path(d) / "settle.tlog")
        try:
            link.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, 30.0, "a HEARTBEAT")
            if not link.armed:
                return False
            _land(link, autopilot, timeout_s)
            return True
        finally:
            link.close()


def fly(autopilot: str, port: int, mission_name: str, config: str, out: Path, timeout_s: float = 240.0) -> dict:
    """One yardstick flight; writes ``out`` and returns its summary."""
    from offboard.config import load_config
    from offboard.mission import load_mission

    cfg, mission = load_config(config), load_mission(mission_name)
    out.mkdir(parents=True, exist_ok=True)
    link, rows = Link(port, out / "flight.tlog"), []
    t_wall = time.monotonic()
    try:
        _prepare(link, autopilot)
        ref, ground_m, ground_ms = _start_reference(link, mission, cfg)
        t_from = _take_off(link, autopilot, ref, ground_m)
        zero_ms = _follow(link, ref, t_from, rows, timeout_s)
        _land(link, autopilot, 120.0)
    finally:
        link.close()
    oc = cfg.outcome
    summary = {"controller": f"{autopilot}-own-position", "mission": mission.name, "reference_zero_boot_ms": zero_ms,
               "truth_anchor": {"boot_ms": ground_ms, "ref_m": list(ground_m)}, "outcome": "landed",
               "tracking_rule": {"lost_threshold_m": oc.lost_threshold_m, "settle_s": oc.settle_s,
                                 "tracked_max_error_m": oc.tracked_max_error_m},
               "reference_from_s": t_from, "wall_s": time.monotonic() - t_wall, "rows": len(rows)}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    with open(out / "controller.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t_s", "ref_pos_x", "ref_pos_y", "ref_pos_z", "pos_x", "pos_y", "pos_z"])
        w.writerows(rows)
    return summary


def fly_settled(v, config: str, run: Path, mission_name: str = "figure8") -> dict:
    """The tests' yardstick flight on SITL ``v`` (tests/sitl.py's Sitl): :func:`fly`, then the vehicle settled on the
    ground whatever happened (it lands itself; not if it failed on the way), for the module's next flight."""
    try:
        s = fly(v.kind, v.port, mission_name, config, run)
    finally:
        settle_on_ground(v.kind, v.port)
    return {"run": run, "wall_s": s["wall_s"]}


def judged_landed(f: dict, label: str, ground_tolerance_m: float | None = 0.3) -> dict:
    """The truth's verdict on a yardstick flight (tests/sitl.py judge_by_truth), printed, after the checks every
    autopilot's own flight must pass: it climbed past 2 m and ended at rest, within ``ground_tolerance_m`` of the
    height it started from (None: not asked, where the simulator's ground is not one height: tests/test_sitl_px4.py)."""
    import sitl

    judged = sitl.judge_by_truth(f["run"])
    print(f"{label}: {f['wall_s']:.1f} s wall; true RMS {judged['rms_m']}, worst {judged['max_after_settle_m']:.3f} m; "
          f"ended {judged['end_height_m']:+.3f} m from its start height, at {judged['end_speed_m_s']:.3f} m/s")
    assert judged["climb_m"] > 2.0 and judged["end_speed_m_s"] < END_SPEED_M_S, judged
    assert ground_tolerance_m is None or abs(judged["end_height_m"]) < ground_tolerance_m, judged
    return judged


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--autopilot", choices=tuple(TRUTH_IDS), required=True)
    ap.add_argument("--udp", type=int, required=True, help="the port the vehicle sends to (udpin 127.0.0.1)")
    ap.add_argument("--mission", default="figure8")
    ap.add_argument("--config", required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--timeout", type=float, default=240.0, help="wall seconds for the reference (default 240)")
    a = ap.parse_args(argv)
    s = fly(a.autopilot, a.udp, a.mission, a.config, a.out, a.timeout)
    print(json.dumps(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
