"""Faults on the real ArduCopter SITL: the SITL killed under the service, the service killed over a flying vehicle,
and a restart of either. Each fault is flown short (the ``hover`` mission, killed during its take-off or hover).

Found through ``ARDUPILOT_SITL`` or ``<repo>/../shared/sitl/arducopter/`` (tests/sitl.py); skipped, with the reason,
where it is absent. The SITL's kill starts its own SITL (``$SITL_SPEEDUP``, default 5) in a fresh folder; the other
three share one (a module fixture: each begins on the ground, disarmed, with the GCS failsafe off, and ends landed),
which saves two of EKF3's boots. Each ends its SITL, and the service, by PID. What the vehicle really does is read from a second MAVLink link the test opens on the SITL's
``--serial1`` (tests/sitl_observer.py): the simulator's truth (SIM_STATE), the mode and armed state, its
STATUSTEXT, so it is seen without the service and after the service is gone. The figures are printed (``-s``) and are in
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

Two SITL boots and five service runs.
"""

from __future__ import annotations

import math
import os
import signal
import time

import pytest

import sitl
import sitl_observer
from service_procs import Proc
from sitl_observer import Observer, armed, contact, height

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
HOVER_SETTLE_S = 3.0  # the Ctrl-C comes this long of the vehicle's time after it first passed 2.4 m (a 10 s hover)
HOLD_WATCH_S = 10.0  # the service's hand-back hold is watched this long of the vehicle's time after its Ctrl-C
GUID_TIMEOUT_S = 0.5  # [service] guided_timeout_s: the service lowers ArduCopter's GUID_TIMEOUT (3 s) to it, its time
FS_GCS_TIMEOUT_S = 5.0  # ArduCopter's default
OBSERVED_RATE_HZ = 50.0  # SIM_STATE and ATTITUDE on the observer's link, the vehicle's time


def start_vehicle(params: dict | None = None):
    """A SITL ready to fly (tests/sitl.py; ``params`` set at its start), with an observer on its serial1;
    (sitl, observer)."""
    obs_port = sitl.free_udp_port()
    v = sitl.arducopter(FOUND, SPEEDUP, extra=("--serial1", f"udpclient:127.0.0.1:{obs_port}"))
    obs = Observer(f"udpin:127.0.0.1:{obs_port}", "arducopter", OBSERVED_RATE_HZ, max_s=900.0)  # (the shared one)
    try:
        ready = sitl.start_ready(v, READY_TIMEOUT_S, params)
    except BaseException:
        obs.close()
        v.stop()
        raise
    print(f"\nArduCopter SITL x{SPEEDUP:g} (instance {v.instance}): ready after {ready.ready_s:.1f} s wall; the "
          f"service flies {CONTROLLER}")
    return v, obs


@pytest.fixture(scope="module")
def shared():
    """One SITL and its observer for the faults that leave it flying (the kill of the SITL has its own)."""
    v, obs = start_vehicle()
    try:
        yield v, obs
    finally:
        obs.close()
        v.stop()


@pytest.fixture
def vehicle(shared):
    """The shared SITL as each test must find it: on the ground, disarmed, the GCS failsafe off (a test that failed
    in the air is landed by the observer first)."""
    v, obs = shared
    assert v.alive(), f"the shared SITL is gone; its log:\n{v.log_tail()}"
    if armed(obs):
        sitl_observer.land_and_measure(obs, LAND)
    obs.set_param("FS_GCS_ENABLE", 0)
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


def test_service_killed_then_restarted_over_a_flying_vehicle(vehicle, tmp_path):
    """The service is killed by its PID mid-flight: ArduCopter flies its last setpoint for GUID_TIMEOUT, then
    levels and holds altitude in GUIDED_NOGPS (no mode change, no landing, no position hold). The service started
    again against that vehicle refuses it (exit code 2, a message saying why) and leaves it flying; the test's
    LAND brings it down and the truth gives the ground contact speed."""
    v, obs = vehicle
    with service(v, tmp_path, "service") as p:
        fly_until_airborne(p, obs, 2.0)
        p.kill()  # SIGKILL, by its PID
        t_kill = time.monotonic()
        row0 = obs.last()[0]
    watch_s = (GUID_TIMEOUT_S + 7.0) / SPEEDUP
    obs.wait(lambda: obs.last()[0][1] >= row0[1] + GUID_TIMEOUT_S + 7.0, 10.0 + 3.0 * watch_s,
             "GUID_TIMEOUT and 7 s more of the vehicle's time after the kill")
    rows, beats = obs.since(t_kill)
    sitl_observer.dump(rows, tmp_path / "after-kill.csv")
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
    sitl_observer.assert_lands_softly(obs, LAND, t_kill)


def test_ctrl_c_in_the_air_hands_back_to_brake_which_holds(vehicle, tmp_path):
    """Ctrl-C (SIGINT, by its PID) to the service in its hover at 2.5 m, settled (3 s after the climb): it asks
    for BRAKE (its default hold) and exits; the vehicle, with no pilot and no RC input, holds by the truth for 10 s
    of its time: armed, in BRAKE, within 0.5 m of its height and 1 m of its place at the Ctrl-C, no ground contact.
    The test's LAND then brings it down softly."""
    v, obs = vehicle
    up: list[float] = []  # the vehicle's time when it first passed 2.4 m

    def settled() -> bool:
        """HOVER_SETTLE_S of its time above 2.4 m, and still (a Ctrl-C at the end of the climb, decelerating at
        0.2 m/s, handed BRAKE a throttle below hover: it sagged 0.35-0.54 m and held there)."""
        row = obs.last()[0]
        if not (armed(obs) and row[4] > 2.4):
            return False
        up[:] = up or [row[1]]
        return row[1] >= up[0] + HOVER_SETTLE_S and abs(row[5]) < 0.1

    with service(v, tmp_path, "service") as p:
        obs.wait(lambda: p.proc.poll() is not None or settled(), SERVICE_TIMEOUT_S,
                 "the service's settled hover at 2.5 m")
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
    sitl_observer.dump(rows, tmp_path / "after-ctrl-c.csv")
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
    sitl_observer.assert_lands_softly(obs, LAND, t_int)


def test_service_killed_with_the_gcs_failsafe_on(vehicle, tmp_path):
    """With ArduCopter's GCS failsafe on (FS_GCS_ENABLE = 5, Land; FS_GCS_TIMEOUT its default 5 s) the service's
    own HEARTBEAT is what it watches: the service killed by its PID mid-flight, the vehicle levels and holds after
    GUID_TIMEOUT, then LANDs by itself about FS_GCS_TIMEOUT after our last HEARTBEAT, and disarms on the ground."""
    v, obs = vehicle
    obs.set_param("FS_GCS_ENABLE", 5)  # (the next test's fixture turns it off again)
    try:
        with service(v, tmp_path, "service") as p:
            fly_until_airborne(p, obs, 2.0)
            p.kill()
            t_kill = time.monotonic()
            row0 = obs.last()[0]
        obs.wait(lambda: obs.last()[1][2] == LAND or not armed(obs), 30.0, "the GCS failsafe's LAND")
        _, beats = obs.since(t_kill)
        t_land = next(b[0] for b in beats if b[2] == LAND)
        # the HEARTBEAT that said LAND can come before the next truth row (50 Hz): wait for that row
        obs.wait(lambda: obs.last()[0][0] >= t_land, 5.0, "a truth row after the LAND")
        rows, _ = obs.since(t_kill)
        at = next(r for r in rows if r[0] >= t_land)
        obs.wait(lambda: not armed(obs), 120.0, "the disarm after the failsafe's LAND")
        rows, _ = obs.since(t_kill)
        sitl_observer.dump(rows, tmp_path / "after-kill.csv")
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
        if v.alive():
            try:
                obs.set_param("FS_GCS_ENABLE", 0)
            except AssertionError as exc:  # (the next test's fixture tries again; the test's own failure stands)
                print(f"FS_GCS_ENABLE not turned off: {exc}")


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
