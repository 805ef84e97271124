"""Faults on the real PX4 SITL (SIH): the hold after the service hands the vehicle back, a second service refused
over that flying vehicle, and the service killed in OFFBOARD (PX4's own offboard-loss failsafe).

Found through ``PX4_SITL`` or ``<repo>/../shared/sitl/px4/`` (tests/sitl.py); skipped, with the reason, where it is
absent. One PX4 for the module (``$SITL_SPEEDUP``, default x5 lockstep, as tests/test_sitl_px4.py), each flight the
``hover`` mission from the ground. What the vehicle really does is read on PX4's GCS link by a second MAVLink link
(tests/sitl_observer.py): PX4's ground truth (HIL_STATE_QUATERNION), its mode and armed state, its STATUSTEXT, so it
is seen without the service and after it has gone. Every process is ended by its PID; where the machine starves
the service's loop, tests/sitl_verdict.py decides what a flight proves. The figures are printed (``-s``) and are in
docs/results/sitl.md "Faults on PX4 SIH".

* Hand-over: the supervisor made to hand over in the hover (``--set supervisor.max_position_error_m=0.05``: EKF2's
  own hover error is more, so it hands over once the rule arms, 10 s into the mission). The service asks for
  AUTO.LOITER and exits; PX4 holds (the truth, for 10 s of its time): armed, in AUTO.LOITER, its height kept, never
  coming down faster than 1 m/s. A second service started over it refuses it (already armed) and sends it
  nothing; the test's AUTO.LAND brings it down under 1 m/s and PX4 disarms.
* Service killed (SIGKILL, by its PID) in its hover in OFFBOARD (configs/missions/hover-long.toml, so the hover lasts
  long enough to be seen: the truth 1.9 m or more up, under 0.3 m/s vertically). PX4 flies the last setpoint for
  COM_OF_LOSS_T, then its offboard-loss failsafe: COM_OBL_RC_ACT (stock 0, Position mode), which needs manual control;
  this SITL has none (COM_RC_IN_MODE 1, no joystick), so NAV_RCL_ACT's action is flown instead (stock 2, Return: PX4
  failsafe.cpp checkModeFallback / manualControlLossFallbackAction). The mode it reports is checked against the one
  its parameters (read from the vehicle) predict; the truth must stay airborne until then and touch down under 1 m/s.
  At x5 PX4's start script sets COM_OF_LOSS_T to 5 s of its time (1 s of wall time, for the x5 clients); the test puts
  it back to the stock 1.0 s just before the kill (and back after), so the delay is a real vehicle's.
"""

from __future__ import annotations

import os
import time

import pytest

import sitl
import sitl_observer as so
import sitl_verdict
from offboard.mavlink.protocol import PX4Mode
from service_procs import Proc

FOUND = sitl.find_px4()
pytestmark = pytest.mark.skipif(bool(FOUND.why), reason=FOUND.why or "PX4 SITL present")

SPEEDUP = sitl.px4_speedup(sitl.speedup(5.0))
CONFIG = "configs/airframes/sih_autopilot.toml"
CONTROLLER = os.environ.get("SITL_FAULTS_CONTROLLER", "ssnn-appc")
SERVICE_TIMEOUT_S = 180.0  # wall, a service run (a cold kernel cache compiles the controller first)
HOLD_WATCH_S = 10.0  # the hand-back hold is watched this long of the vehicle's time
# ours: over HOLD_WATCH_S the hold keeps within these of the truth at the hand-over. PX4 holds EKF2's estimate, which
# is itself 0.25-0.4 m RMS off the truth here and wanders: measured in eight holds, 0.17-0.48 m of height (one
# climbed 0.5 m in 2 s, 8 s into its hold, EKF2's height moving) and 0.43-1.07 m of drift (docs/results/sitl.md);
# a fall or a fly-away breaks them
HOLD_HEIGHT_BOUND_M = 0.75
HOLD_DRIFT_BOUND_M = 2.0
MAX_DOWN_SPEED_M_S = 1.0  # never coming down faster than this in a hold; no ground contact faster than this
STOCK_COM_OF_LOSS_T_S = 1.0  # PX4 commander_params.c PARAM_DEFINE_FLOAT(COM_OF_LOSS_T, 1.0f)
FAILSAFE_PARAMS = ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RC_IN_MODE", "NAV_RCL_ACT", "COM_RCL_EXCEPT",
                   "NAV_DLL_ACT")
OBSERVED_RATE_HZ = 25.0  # truth and ATTITUDE on the observer's link, the vehicle's time
# ours: "in its hover" by the truth. The missions' 2.5 m is EKF2's height, which is 0.2-0.5 m off the truth here
# (docs/results/sitl.md): a 2.4 m bound was never met in one CI run, whose hover ended without the kill
HOVER_M = 1.9
KILL_MISSION = "configs/missions/hover-long.toml"  # 40 s of hover (8 s of wall time at x5) to see it in and kill


class Watch:
    """The module's observer, on the current SITL's GCS link (PX4 sends to the first address it hears from, so one
    observer per PX4 process: a new one when :class:`sitl_verdict.Vehicle` restarts it)."""

    def __init__(self):
        self.sitl, self.obs = None, None

    def of(self, v: sitl.Sitl) -> so.Observer:
        if self.sitl is not v:
            self.close()
            self.obs = so.Observer(f"udpout:127.0.0.1:{18570 + v.instance}", "px4", OBSERVED_RATE_HZ, max_s=1800.0)
            self.sitl = v
            self.obs.wait(lambda: len(self.obs.truth) > 5, 30.0, "PX4's ground truth on the observer's link")
        return self.obs

    def close(self) -> None:
        if self.obs is not None:
            self.obs.close()
        self.sitl = self.obs = None


@pytest.fixture(scope="module")
def vehicle():
    yield from sitl_verdict.running(sitl_verdict.Vehicle(lambda s: sitl.px4(FOUND, s), SPEEDUP, 60.0, "PX4 SIH"))


@pytest.fixture(scope="module")
def watch():
    w = Watch()
    try:
        yield w
    finally:
        w.close()


def service(v: sitl.Sitl, run, name: str, *extra: str, mission: str = "hover") -> Proc:
    run.mkdir(parents=True, exist_ok=True)
    args = ["--udp", v.port, "--config", CONFIG, "--controller", CONTROLLER, "--output", "attitude",
            "--mission", mission, "--no-zenoh", "--out", run / f"{name}-out", *extra]
    return Proc("offboard", args, run, name, timeout_s=SERVICE_TIMEOUT_S)


def in_mode(obs: so.Observer, mode: PX4Mode) -> bool:
    return so.armed(obs) and so.mode(obs) == mode


def settle(obs: so.Observer) -> dict | None:
    """The vehicle back on the ground for the module's next flight: if armed, AUTO.LAND and the disarm (measured)."""
    return so.land_and_measure(obs, PX4Mode.AUTO_LAND) if so.armed(obs) else None


def expected_failsafe(p: dict) -> PX4Mode:
    """The mode PX4's offboard-loss failsafe flies, from its parameters (failsafe.cpp checkModeFallback): COM_OBL_RC_ACT
    0-2 (Position, Altitude, Stabilized) need manual control, and without it (COM_RC_IN_MODE 1 and no joystick
    here) NAV_RCL_ACT's action is flown; 3-5 are Return, Land, Hold."""
    obl = {3: PX4Mode.AUTO_RTL, 4: PX4Mode.AUTO_LAND, 5: PX4Mode.AUTO_LOITER}
    rcl = {1: PX4Mode.AUTO_LOITER, 2: PX4Mode.AUTO_RTL, 3: PX4Mode.AUTO_LAND}
    if p["COM_OBL_RC_ACT"] in obl:
        return obl[p["COM_OBL_RC_ACT"]]
    return rcl.get(p["NAV_RCL_ACT"], PX4Mode.AUTO_RTL)


def fly_handover(watch: Watch):
    """The hand-over flight (module docstring), as :func:`sitl_verdict.fly_trusted` flies it: what the check needs."""

    def fly(v: sitl.Sitl, run) -> dict:
        obs = watch.of(v)
        f = {"run": run / "service-out", "t0": time.monotonic()}
        try:
            with service(v, run, "service", "--set", "supervisor.max_position_error_m=0.05") as p:
                f["rc"] = p.wait()
            f["err"] = p.stderr
            _watch_hold(obs, f, v, run)
        finally:
            f["landed"] = settle(obs)
        return f

    return fly


def _watch_hold(obs: so.Observer, f: dict, v: sitl.Sitl, run) -> None:
    """After the service's exit: the hold watched by the truth for HOLD_WATCH_S of the vehicle's time from the first
    AUTO.LOITER seen, a second service started (and refused) meanwhile."""
    rows, beats = obs.since(f["t0"])
    # (armed in AUTO.LOITER, PX4's mode on the ground, also before OFFBOARD: the service arms first)
    last_offboard = max((i for i, b in enumerate(beats) if b[2] == PX4Mode.OFFBOARD), default=len(beats))
    t_hold = next((b[0] for b in beats[last_offboard:] if b[1] and b[2] == PX4Mode.AUTO_LOITER), None)
    if t_hold is None or not so.armed(obs):
        return
    row0 = next(r for r in rows if r[0] >= t_hold - 0.2)  # (a HEARTBEAT comes once a second of its time)
    with service(v, run, "again") as p2:
        f["rc2"] = p2.wait()
    f["err2"] = p2.stderr
    obs.wait(lambda: obs.last()[0][1] >= row0[1] + HOLD_WATCH_S, 10.0 + 3.0 * HOLD_WATCH_S / v.speedup,
             f"{HOLD_WATCH_S:g} s of the vehicle's time in the hold")
    rows, beats = obs.since(row0[0])
    so.dump(rows, run / "hold.csv")
    f.update(row0=row0, rows=rows, beats=beats)


def check_handover(f: dict) -> None:
    err = f.get("err", "")
    assert f.get("rc") == 1, err[-3000:]  # (1: stopped early, the vehicle handed back by design)
    assert "max_position_error_m" in err and "requested hold (AUTO/LOITER): result 0" in err, err[-3000:]
    assert "rows" in f, f"never armed in AUTO.LOITER after the hand-over: {err[-2000:]}"
    row0, rows, beats = f["row0"], f["rows"], f["beats"]
    first = [r for r in rows if r[1] <= row0[1] + HOLD_WATCH_S]
    print(f"\nhand-over at {row0[4]:.2f} m (truth), AUTO.LOITER: modes {sorted({so.px4_name(b[2]) for b in beats})}, "
          f"armed {all(b[1] for b in beats)}; over its first {HOLD_WATCH_S:g} s {_hold_text(first, row0)}; over the "
          f"whole watch ({rows[-1][1] - row0[1]:.1f} s, the second service's start inside it) {_hold_text(rows, row0)}")
    print("the second service: rc", f.get("rc2"), "\n" + "\n".join(f.get("err2", "").strip().splitlines()[-3:]))
    assert all(b[1] and b[2] == PX4Mode.AUTO_LOITER for b in beats), "left the hold (or disarmed) by itself"
    assert rows[-1][1] - row0[1] >= HOLD_WATCH_S - 0.5
    assert max(abs(r[4] - row0[4]) for r in first) < HOLD_HEIGHT_BOUND_M, "it kept its height"
    assert max(_drift(r, row0) for r in first) < HOLD_DRIFT_BOUND_M, "it kept its place"
    assert max(r[5] for r in rows) < MAX_DOWN_SPEED_M_S and min(r[4] for r in rows) > 1.0
    assert f.get("rc2") == 2 and "already armed" in f.get("err2", ""), f.get("err2", "")[-3000:]
    landed = f["landed"]
    assert landed is not None, "disarmed before the test's AUTO.LAND"
    print(f"AUTO.LAND from {landed['from_height_m']:.2f} m: on the ground after {landed['land_s']:.1f} s, contact "
          f"speed {landed['contact_speed_m_s']:.2f} m/s (truth), disarmed")
    assert landed["contact_speed_m_s"] < MAX_DOWN_SPEED_M_S


def _drift(r, row0) -> float:
    return ((r[2] - row0[2]) ** 2 + (r[3] - row0[3]) ** 2) ** 0.5


def _hold_text(rows, row0) -> str:
    heights = [r[4] for r in rows]
    return (f"height {min(heights):.2f}-{max(heights):.2f} m, drift {max(_drift(r, row0) for r in rows):.2f} m, "
            f"down speed at most {max(r[5] for r in rows):.2f} m/s")


def test_handover_holds_in_auto_loiter_and_a_second_service_is_refused(vehicle, watch, tmp_path):
    """The service hands the vehicle back mid-hover (its supervisor, forced): it asks for AUTO.LOITER (result 0) and
    exits 1; PX4 holds it, by the truth, for 10 s of its time (armed, AUTO.LOITER, within 0.75 m of its height and
    2 m of its place) and on while a second service is started, which refuses it (exit 2, "already armed"); never
    down faster than 1 m/s. AUTO.LAND brings it down under 1 m/s, and PX4 disarms."""
    sitl_verdict.fly_trusted(vehicle, fly_handover(watch), check_handover, tmp_path)


def fly_killed(watch: Watch):
    """The service killed in its hover (module docstring): what the check needs."""

    def fly(v: sitl.Sitl, run) -> dict:
        obs = watch.of(v)
        f = {"run": run / "service-out", "params": obs.read_params(FAILSAFE_PARAMS)}
        try:
            with service(v, run, "service", mission=KILL_MISSION) as p:
                obs.wait(lambda: p.proc.poll() is not None or (in_mode(obs, PX4Mode.OFFBOARD) and
                                                              so.height(obs) > HOVER_M
                                                              and abs(obs.last()[0][5]) < 0.3),
                         SERVICE_TIMEOUT_S, "the service's hover")
                if p.proc.poll() is None:
                    f["of_loss_t_s"] = _set_param(obs, "COM_OF_LOSS_T", STOCK_COM_OF_LOSS_T_S)
                    p.kill()  # SIGKILL, by its PID
                    f["t_kill"], f["row0"] = time.monotonic(), obs.last()[0]
            f["err"] = p.stderr
            if "t_kill" in f:
                _watch_failsafe(obs, f, run)
        finally:
            if f["params"].get("COM_OF_LOSS_T") is not None:
                _set_param(obs, "COM_OF_LOSS_T", f["params"]["COM_OF_LOSS_T"])
            f["landed"] = settle(obs)
        return f

    return fly


def _set_param(obs: so.Observer, name: str, value: float) -> float | None:
    """PARAM_SET (float), and the value PX4 echoes (None: no echo within 5 s of wall time)."""
    from offboard.mavlink.protocol import M

    with obs.lock:
        obs.params.pop(name, None)
    obs.conn.mav.param_set_send(obs.sysid, 1, name.encode(), float(value), M.MAV_PARAM_TYPE_REAL32)
    return obs.read_params([name], 5.0)[name]


def _watch_failsafe(obs: so.Observer, f: dict, run) -> None:
    """After the kill: the failsafe's mode, then its own landing and disarm (bounded), watched by the truth."""
    t_kill = f["t_kill"]
    obs.wait(lambda: so.mode(obs) != PX4Mode.OFFBOARD or not so.armed(obs), 30.0, "PX4 leaving OFFBOARD")
    _, beats = obs.since(t_kill)
    f["failsafe"] = next(b for b in beats if b[2] != PX4Mode.OFFBOARD or not b[1])
    try:
        obs.wait(lambda: not so.armed(obs), 60.0 + 120.0 / obs_speed(obs), "the failsafe's own landing and disarm")
    except AssertionError:
        pass  # (the check says so; the test's AUTO.LAND then brings it down)
    rows, beats = obs.since(t_kill)
    so.dump(rows, run / "after-kill.csv")
    f.update(rows=rows, beats=beats, texts=[t for w, t in obs.texts if w >= t_kill], disarmed=not so.armed(obs))


def obs_speed(obs: so.Observer) -> float:
    """The vehicle's clock against the wall's over the observer's last second or so (>= 1)."""
    rows = obs.truth[-100:]
    span = rows[-1][0] - rows[0][0] if len(rows) > 1 else 0.0
    return max(1.0, (rows[-1][1] - rows[0][1]) / span) if span > 0 else 1.0


def check_killed(f: dict) -> None:
    p = f["params"]
    assert "t_kill" in f, f"the service ended before its hover: {f.get('err', '')[-3000:]}"
    assert None not in p.values() and f["of_loss_t_s"] is not None, f"parameters not read or set: {p}, {f}"
    want = expected_failsafe(p)
    row0, rows, fs = f["row0"], f["rows"], f["failsafe"]
    at = next(r for r in rows if r[0] >= fs[0])
    print(f"\nPX4's parameters: {p}; COM_OF_LOSS_T set to {f['of_loss_t_s']} s for the kill")
    print(f"service killed at t={row0[1]:.2f} s, {row0[4]:.2f} m up: PX4 in {so.px4_name(fs[2])} (armed {fs[1]}) "
          f"{at[1] - row0[1]:.2f} s of its time later, at {at[4]:.2f} m; modes after the kill "
          f"{[so.px4_name(m) for m in dict.fromkeys(b[2] for b in f['beats'])]}; it said {f['texts']}")
    assert fs[1] and fs[2] == want, f"PX4 flew {so.px4_name(fs[2])}, its parameters say {want.name}"
    # its 1 Hz HEARTBEAT shows the change up to 1 s late (its time); commander checks at 10 Hz
    assert f["of_loss_t_s"] - 0.2 <= at[1] - row0[1] <= f["of_loss_t_s"] + 1.5
    assert min((r[4] for r in rows if r[0] <= fs[0]), default=row0[4]) > 1.0, "it came down before the failsafe"
    assert f["disarmed"], f"the failsafe ({want.name}) did not land and disarm it: {f['texts']}"
    touch, speed = so.contact([r for r in rows if r[0] >= fs[0]])
    print(f"on the ground {touch[1] - row0[1]:.1f} s after the kill, highest {max(r[4] for r in rows):.2f} m, contact "
          f"speed {speed:.2f} m/s (truth), disarmed by itself")
    assert speed < MAX_DOWN_SPEED_M_S


def test_service_killed_in_offboard_px4_failsafe_takes_over(vehicle, watch, tmp_path):
    """The service is killed (SIGKILL, by its PID) in its hover in OFFBOARD: COM_OF_LOSS_T (the stock 1 s) later PX4
    reports the mode its offboard-loss failsafe's parameters say (here AUTO.RTL), the truth airborne until then; it
    lands by itself under 1 m/s and disarms."""
    sitl_verdict.fly_trusted(vehicle, fly_killed(watch), check_killed, tmp_path)
