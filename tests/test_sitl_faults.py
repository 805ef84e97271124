"""Faults on the real ArduCopter SITL: the SITL killed under the service, the service killed over a flying vehicle,
and a restart of either. Each fault is flown short (the ``hover`` mission, killed during its take-off or hover).

Found through ``ARDUPILOT_SITL`` or ``<repo>/../shared/sitl/arducopter/`` (tests/sitl.py); skipped, with the reason,
where it is absent. Each test starts its own SITL (``$SITL_SPEEDUP``, default 5) in a fresh folder and ends it, and
the service, by PID. What the vehicle really does is read from a second MAVLink link the test opens on the SITL's
``--serial1`` (:class:`Observer`): the simulator's truth (SIM_STATE), the mode and armed state, its STATUSTEXT, so it
is seen without the service and after the service is gone. The figures are printed (``-s``) and are in
docs/results/sitl.md "Faults".

* SITL killed (SIGKILL) mid-flight, and a new SITL started at once on the same port (a reboot under a running
  service): the service ends ``lost`` (exit code 2) quickly, with the reason in its summary and log, and never
  flies the new vehicle (it is heard from a new address and ignored; it stays disarmed).
* Service killed (SIGKILL) mid-flight: ArduCopter flies the last setpoint for GUID_TIMEOUT (the service lowers it
  from 3 s to 0.5 s: at 3 s the last take-off setpoint flew the SITL into the ground), then levels and holds its
  altitude in GUIDED_NOGPS, with no position hold and no mode change; then the service is started again against
  that flying vehicle: it refuses, says why, and the vehicle flies on untouched; the test's LAND brings it down,
  and its ground contact speed is the truth's.
* Service stopped by Ctrl-C (SIGINT) in its hover: it hands the vehicle back in BRAKE (``[service] ardupilot_hold``,
  its default), which holds position and altitude with no pilot: watched for 10 s of the vehicle's time by the
  truth, then the test's LAND. (LOITER, the old hold, flies the pilot's throttle stick: with no RC input it came
  down and hit the ground at 2.49 m/s.)
* Service killed with ArduCopter's GCS failsafe on (FS_GCS_ENABLE = 5): the service's own HEARTBEATs stop, and the
  vehicle LANDs by itself FS_GCS_TIMEOUT later and disarms.

Four SITL boots and five service runs: ~85 s at x5 on a quiet machine for the first three, the Ctrl-C ~35 s.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time

import pytest

import sitl
from service_procs import Proc
from sitl_truth import EARTH_RADIUS_M

FOUND = sitl.find_arducopter()
pytestmark = pytest.mark.skipif(bool(FOUND.why), reason=FOUND.why or "ArduCopter SITL present")

SPEEDUP = sitl.speedup(5.0)
CONFIG = "configs/airframes/ardupilot_quad_autopilot.toml"
# the controller the service flies (the faults are the service's, not the controller's: docs/results/sitl.md
# "Faults" has both of ours, flown with this set to px4-pos too)
CONTROLLER = os.environ.get("SITL_FAULTS_CONTROLLER", "ssnn-appc")
READY_TIMEOUT_S = 120.0  # wall: boot to "EKF3 IMU0 is using GPS", ~42 s of its time
SERVICE_TIMEOUT_S = 180.0  # wall, a service run (a cold kernel cache compiles the controller first)
GUIDED_NOGPS, LAND, BRAKE = 20, 9, 17  # ArduCopter custom modes
HOLD_WATCH_S = 10.0  # the service's hand-back hold is watched this long of the vehicle's time after its Ctrl-C
GUID_TIMEOUT_S = 0.5  # [service] guided_timeout_s: the service lowers ArduCopter's GUID_TIMEOUT (3 s) to it, its time
FS_GCS_TIMEOUT_S = 5.0  # ArduCopter's default
OBSERVED_RATE_HZ = 50.0  # SIM_STATE and ATTITUDE on the observer's link, the vehicle's time


class Observer:
    """A pymavlink link on the SITL's serial1 (``udpin:127.0.0.1:port``), read by a thread until :meth:`close`
    (bounded by ``max_s`` of wall time). It asks for SIM_STATE and ATTITUDE on its own channel and keeps: ``truth``
    (wall s, vehicle s, east m, north m, height m over the first sample, down speed m/s), ``beats`` (wall s, armed,
    custom mode, system status) and ``texts`` (wall s, STATUSTEXT)."""

    def __init__(self, port: int, max_s: float = 300.0):
        from offboard.mavlink.protocol import M  # noqa: F401  (MAVLink 2 before pymavlink.mavutil)
        from pymavlink import mavutil

        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=249, source_component=190,
                                               dialect="ardupilotmega")
        self.truth, self.beats, self.texts = [], [], []
        self.att_ms, self.origin, self.asked_s = None, None, 0.0
        self.lock, self.done = threading.Lock(), threading.Event()
        self.deadline = time.monotonic() + max_s
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        from offboard.mavlink.protocol import M

        while not self.done.is_set() and time.monotonic() < self.deadline:
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            now = time.monotonic()
            if not self.truth and now - self.asked_s > 1.0 and self.beats:  # (again until SIM_STATE comes)
                self.asked_s = now
                for mid in (108, M.MAVLINK_MSG_ID_ATTITUDE):
                    self.conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid,
                                                    1e6 / OBSERVED_RATE_HZ, 0, 0, 0, 0, 0)
            if msg is None:
                continue
            self._take(msg, now, M)

    def _take(self, msg, now: float, M) -> None:
        t = msg.get_type()
        with self.lock:
            if t == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.beats.append((now, bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), msg.custom_mode,
                                   msg.system_status))
            elif t == "ATTITUDE":
                self.att_ms = msg.time_boot_ms
            elif t == "STATUSTEXT":
                self.texts.append((now, msg.text))
            elif t == "SIM_STATE" and self.att_ms is not None:
                lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
                if self.origin is None:
                    self.origin = (lat, lon, float(msg.alt), math.cos(math.radians(lat)))
                o = self.origin
                north = math.radians(lat - o[0]) * EARTH_RADIUS_M
                east = math.radians(lon - o[1]) * EARTH_RADIUS_M * o[3]
                self.truth.append((now, self.att_ms / 1000.0, east, north, float(msg.alt) - o[2], float(msg.vd)))

    def last(self):
        with self.lock:
            return (self.truth[-1] if self.truth else None), (self.beats[-1] if self.beats else None)

    def since(self, wall_s: float):
        with self.lock:
            return [r for r in self.truth if r[0] >= wall_s], [b for b in self.beats if b[0] >= wall_s]

    def wait(self, pred, timeout_s: float, what: str) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if pred():
                return
            time.sleep(0.02)
        raise AssertionError(f"timed out after {timeout_s:g} s waiting for {what}")

    def set_mode(self, mode: int) -> None:
        from offboard.mavlink.protocol import M

        self.conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode,
                                        0, 0, 0, 0, 0)

    def close(self) -> None:
        self.done.set()
        self.thread.join(timeout=2.0)
        self.conn.close()


def height(obs: Observer) -> float:
    row, _ = obs.last()
    return row[4] if row else 0.0


def armed(obs: Observer) -> bool:
    _, beat = obs.last()
    return bool(beat and beat[1])


def start_vehicle(params: dict | None = None):
    """A SITL ready to fly (tests/sitl.py; ``params`` set at its start), with an observer on its serial1;
    (sitl, observer)."""
    obs_port = sitl.free_udp_port()
    v = sitl.arducopter(FOUND, SPEEDUP, extra=("--serial1", f"udpclient:127.0.0.1:{obs_port}"))
    obs = Observer(obs_port)
    try:
        ready = sitl.start_ready(v, READY_TIMEOUT_S, params)
    except BaseException:
        obs.close()
        v.stop()
        raise
    print(f"\nArduCopter SITL x{SPEEDUP:g} (instance {v.instance}): ready after {ready.ready_s:.1f} s wall; the "
          f"service flies {CONTROLLER}")
    return v, obs


def service(v: sitl.Sitl, run, name: str) -> Proc:
    run.mkdir(parents=True, exist_ok=True)
    args = ["--udp", v.port, "--config", CONFIG, "--controller", CONTROLLER, "--output", "attitude",
            "--mission", "hover", "--no-zenoh", "--out", run / f"{name}-out"]
    return Proc("offboard", args, run, name, timeout_s=SERVICE_TIMEOUT_S)


def fly_until_airborne(p: Proc, obs: Observer, min_height_m: float = 1.5) -> None:
    """Wait (bounded) until the service flies the vehicle above ``min_height_m`` by the truth."""
    obs.wait(lambda: p.proc.poll() is not None or (armed(obs) and height(obs) > min_height_m), SERVICE_TIMEOUT_S,
             f"the service's take-off past {min_height_m} m")
    assert p.proc.poll() is None, f"the service ended before the take-off: {p.stderr[-3000:]}"


def land_and_measure(obs: Observer, timeout_s: float = 120.0) -> dict:
    """The observer's LAND; wait for the disarm; the truth at ground contact (:func:`contact`)."""
    t0 = time.monotonic()
    for _ in range(5):
        obs.set_mode(LAND)
        try:
            obs.wait(lambda: obs.last()[1][2] == LAND or not armed(obs), 3.0, "LAND")
            break
        except AssertionError:
            continue
    obs.wait(lambda: not armed(obs), timeout_s, "the disarm after LAND")
    rows, _ = obs.since(t0)
    touch, speed = contact(rows)
    return {"contact_speed_m_s": speed, "land_s": touch[1] - rows[0][1], "from_height_m": rows[0][4]}


def assert_lands_softly(obs: Observer, since_wall_s: float) -> None:
    """The observer's LAND (:func:`land_and_measure`) touches down under 1 m/s by the truth; said with the
    vehicle's texts since ``since_wall_s``."""
    landed = land_and_measure(obs)
    print(f"LAND from {landed['from_height_m']:.2f} m: on the ground after {landed['land_s']:.1f} s, contact "
          f"speed {landed['contact_speed_m_s']:.2f} m/s (truth); it said "
          f"{[t for w, t in obs.texts if w >= since_wall_s]}")
    assert landed["contact_speed_m_s"] < 1.0


def contact(rows) -> tuple:
    """The truth's ground contact in the observer's ``rows``: the first row within 0.05 m of the ground, and the
    largest down speed (m/s) in the 0.3 s of vehicle time before it."""
    touch = next((r for r in rows if r[4] < 0.05), rows[-1])
    return touch, max(r[5] for r in rows if touch[1] - 0.3 <= r[1] <= touch[1])


def test_sitl_killed_and_restarted_under_the_service(tmp_path):
    """The SITL is killed by its PID mid-flight and a new one started at once on the same port: the service ends
    ``lost`` within a few seconds (its state timeout, 1 s of wall time, and its hand-back attempts), exit code 2,
    the reason in its summary and log; it never flies the new vehicle, which stays disarmed."""
    v, obs = start_vehicle()
    new = None
    try:
        with service(v, tmp_path, "service") as p:
            fly_until_airborne(p, obs)
            os.kill(v.proc.pid, signal.SIGKILL)
            t_kill = time.monotonic()
            boot_kill = obs.last()[0][1]
            new = sitl.arducopter(FOUND, SPEEDUP, port=v.port).start()  # a reboot: the same port, a new process
            obs.wait(lambda: p.proc.poll() is not None or "error: vehicle" in p.stderr, 60.0, "the service's verdict")
            t_said = time.monotonic()
            rc = p.wait(60.0)
            t_end = time.monotonic()
        err = p.stderr
        summary = _summary(tmp_path / "service-out")
        print(f"SITL killed at its t={boot_kill:.2f} s: the service said lost after {t_said - t_kill:.2f} s wall "
              f"({SPEEDUP * (t_said - t_kill):.1f} s of the vehicle's clock had it lived), ended rc {rc} after "
              f"{t_end - t_kill:.2f} s; outcome "
              f"{summary.get('outcome')}; reason {summary.get('stop_reason')!r}; lost_at_s {summary.get('lost_at_s')}")
        print("its last words:\n" + "\n".join(err.strip().splitlines()[-6:]))
        assert rc == 2, err[-3000:]
        assert summary["outcome"] == "lost"
        assert "lost" in summary["stop_reason"] and "lost" in err
        # its watchdog's state_timeout_s (1 s of wall time) and the test's 20 ms look at its log, with a margin for
        # a loaded machine; then the hand-back attempts on a dead link and the run folder
        assert t_said - t_kill < 1.0 + 2.0
        assert new.alive()
        _assert_never_armed(new)
    finally:
        obs.close()
        if new is not None:
            new.stop()
        v.stop()


def test_service_killed_then_restarted_over_a_flying_vehicle(tmp_path):
    """The service is killed by its PID mid-flight: ArduCopter flies its last setpoint for GUID_TIMEOUT, then
    levels and holds altitude in GUIDED_NOGPS (no mode change, no landing, no position hold). The service started
    again against that vehicle refuses it (exit code 2, a message saying why) and leaves it flying; the test's
    LAND brings it down and the truth gives the ground contact speed."""
    v, obs = start_vehicle()
    try:
        with service(v, tmp_path, "service") as p:
            fly_until_airborne(p, obs, 2.0)
            p.kill()  # SIGKILL, by its PID
            t_kill = time.monotonic()
            row0 = obs.last()[0]
        watch_s = (GUID_TIMEOUT_S + 7.0) / SPEEDUP
        obs.wait(lambda: obs.last()[0][1] >= row0[1] + GUID_TIMEOUT_S + 7.0, 10.0 + 3.0 * watch_s,
                 "GUID_TIMEOUT and 7 s more of the vehicle's time after the kill")
        rows, beats = obs.since(t_kill)
        _dump(rows, tmp_path / "after-kill.csv")
        drift = max(math.hypot(r[2] - row0[2], r[3] - row0[3]) for r in rows)
        heights = [r[4] for r in rows]
        print(f"service killed at t={row0[1]:.2f} s, {row0[4]:.2f} m up: over the next {rows[-1][1] - row0[1]:.1f} s "
              f"(its time) modes {sorted({b[2] for b in beats})}, armed {all(b[1] for b in beats)}, height "
              f"{min(heights):.2f}-{max(heights):.2f} m, drift {drift:.2f} m")
        assert all(b[1] and b[2] == GUIDED_NOGPS for b in beats), beats
        assert min(heights) > 1.0
        with service(v, tmp_path, "again") as p2:
            rc = p2.wait(SERVICE_TIMEOUT_S)
        err2 = p2.stderr
        rows2, beats2 = obs.since(t_kill)
        print("started again: rc", rc, "\n" + "\n".join(err2.strip().splitlines()[-4:]))
        assert rc == 2, err2[-3000:]
        assert "already armed" in err2
        assert all(b[1] and b[2] == GUIDED_NOGPS for b in beats2), "the refusing service touched the vehicle"
        assert min(r[4] for r in rows2) > 1.0
        assert_lands_softly(obs, t_kill)
    finally:
        obs.close()
        v.stop()


def test_ctrl_c_in_the_air_hands_back_to_brake_which_holds(tmp_path):
    """Ctrl-C (SIGINT, by its PID) to the service in its hover at 2.5 m: it asks for BRAKE (its default hold) and
    exits; the vehicle, with no pilot and no RC input, holds by the truth for 10 s of its time: armed, in BRAKE,
    within 0.5 m of its height and 1 m of its place at the Ctrl-C, no ground contact. The test's LAND then brings
    it down softly."""
    v, obs = start_vehicle()
    try:
        with service(v, tmp_path, "service") as p:
            obs.wait(lambda: p.proc.poll() is not None or (armed(obs) and height(obs) > 2.4
                                                           and abs(obs.last()[0][5]) < 0.3),
                     SERVICE_TIMEOUT_S, "the service's hover at 2.5 m")
            assert p.proc.poll() is None, f"the service ended before its hover: {p.stderr[-3000:]}"
            p.interrupt()  # SIGINT, by its PID
            t_int = time.monotonic()
            row0 = obs.last()[0]
            rc = p.wait(60.0)
        err = p.stderr
        print(f"Ctrl-C at t={row0[1]:.2f} s, {row0[4]:.2f} m up, down speed {row0[5]:.2f} m/s: rc {rc}\n"
              + "\n".join(line for line in err.splitlines() if "requested" in line or "answered" in line))
        assert "requested hold (BRAKE): result 0" in err, err[-3000:]
        obs.wait(lambda: obs.last()[0][1] >= row0[1] + HOLD_WATCH_S, 10.0 + 3.0 * HOLD_WATCH_S / SPEEDUP,
                 f"{HOLD_WATCH_S:g} s of the vehicle's time after the Ctrl-C")
        rows, beats = obs.since(t_int)
        _dump(rows, tmp_path / "after-ctrl-c.csv")
        t_brake = next((b[0] for b in beats if b[2] == BRAKE), None)
        assert t_brake is not None, f"never in BRAKE: modes {sorted({b[2] for b in beats})}"
        held = [r for r in rows if r[0] >= t_brake]
        drift = max(math.hypot(r[2] - row0[2], r[3] - row0[3]) for r in rows)
        heights = [r[4] for r in rows]
        print(f"BRAKE after {held[0][1] - row0[1]:.2f} s of its time; over {rows[-1][1] - row0[1]:.1f} s: modes "
              f"{sorted({b[2] for b in beats})}, armed {all(b[1] for b in beats)}, height {min(heights):.2f}-"
              f"{max(heights):.2f} m, drift {drift:.2f} m, down speed at most {max(r[5] for r in rows):.2f} m/s")
        assert rows[-1][1] - held[0][1] >= HOLD_WATCH_S - 1.0, "held for (nearly) the whole watch"
        assert all(b[1] and b[2] == BRAKE for b in beats if b[0] >= t_brake), beats
        assert min(heights) > row0[4] - 0.5 and max(heights) < row0[4] + 0.5, "it held its altitude"
        assert drift < 1.0, "it held its place"
        assert_lands_softly(obs, t_int)
    finally:
        obs.close()
        v.stop()


def test_service_killed_with_the_gcs_failsafe_on(tmp_path):
    """With ArduCopter's GCS failsafe on (FS_GCS_ENABLE = 5, Land; FS_GCS_TIMEOUT its default 5 s) the service's
    own HEARTBEAT is what it watches: the service killed by its PID mid-flight, the vehicle levels and holds after
    GUID_TIMEOUT, then LANDs by itself about FS_GCS_TIMEOUT after our last HEARTBEAT, and disarms on the ground."""
    v, obs = start_vehicle({"FS_GCS_ENABLE": 5})
    try:
        with service(v, tmp_path, "service") as p:
            fly_until_airborne(p, obs, 2.0)
            p.kill()
            t_kill = time.monotonic()
            row0 = obs.last()[0]
        obs.wait(lambda: obs.last()[1][2] == LAND or not armed(obs), 30.0, "the GCS failsafe's LAND")
        _, beats = obs.since(t_kill)
        t_land = next(b[0] for b in beats if b[2] == LAND)
        rows, _ = obs.since(t_kill)
        at = next(r for r in rows if r[0] >= t_land)
        obs.wait(lambda: not armed(obs), 120.0, "the disarm after the failsafe's LAND")
        rows, _ = obs.since(t_kill)
        _dump(rows, tmp_path / "after-kill.csv")
        touch, speed = contact([r for r in rows if r[0] > t_land])
        texts = [t for w, t in obs.texts if w >= t_kill]
        print(f"service killed at t={row0[1]:.2f} s, {row0[4]:.2f} m up: LAND after {at[1] - row0[1]:.1f} s of its time "
              f"at {at[4]:.2f} m; on the ground {touch[1] - row0[1]:.1f} s after the kill, contact speed {speed:.2f} m/s "
              f"(truth); it said {texts}")
        assert min(r[4] for r in rows if r[0] < t_land) > 1.0, "it came down before the failsafe"
        # our HEARTBEATs come every second of its clock: the LAND is FS_GCS_TIMEOUT after the last, 4-5 s after the
        # kill (and the vehicle's 10 Hz failsafe check)
        assert FS_GCS_TIMEOUT_S - 1.5 <= at[1] - row0[1] <= FS_GCS_TIMEOUT_S + 1.0
        assert speed < 1.0
    finally:
        obs.close()
        v.stop()


def _dump(rows, path) -> None:
    """The observer's truth rows as CSV (for the docs page's figures and a failure's post-mortem)."""
    with open(path, "w") as f:
        f.write("wall_s,vehicle_s,east_m,north_m,height_m,down_speed_m_s\n")
        f.writelines(",".join(f"{x:.4f}" for x in r) + "\n" for r in rows)


def _summary(run) -> dict:
    import json

    path = run / "summary.json"
    assert path.exists(), f"no run folder summary at {path}"
    return json.loads(path.read_text())


def _assert_never_armed(v: sitl.Sitl) -> None:
    """The restarted vehicle's HEARTBEATs (on the service's port, free again) say disarmed."""
    from offboard.mavlink.protocol import M  # noqa: F401
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{v.port}", source_system=248, dialect="ardupilotmega")
    try:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10.0)
        assert hb is not None, "the restarted SITL sends no HEARTBEAT"
        assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "the restarted vehicle was armed"
    finally:
        conn.close()
