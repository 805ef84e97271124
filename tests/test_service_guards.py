"""What one packet may change (issue 10), without a network: the plausibility of state messages, confirmed mode
and armed changes, a disarm or a crash in flight, never a non-finite setpoint; and the bounds on memory and disk
(the bounded recorder with its running metrics, the capped tlog)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from offboard.control.types import ControlOutput, Reference, VehicleState
from offboard.recorder import FlightRecorder, RunInfo
from offboard.runlog import summarize, write_run
from offboard.service.decoder import StateDecoder, VehicleInfo
from offboard.service.setpoints import OutputMode, SetpointEncoder

LOITER, OFFBOARD = (4 << 16) | (3 << 24), 6 << 16
ARMED = 128 | 1


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def att(ms, roll=0.0, pitch=0.0, yaw=0.0, p=0.0, q=0.0, r=0.0):
    return SimpleNamespace(get_type=lambda: "ATTITUDE", time_boot_ms=ms, roll=roll, pitch=pitch, yaw=yaw,
                           rollspeed=p, pitchspeed=q, yawspeed=r)


def pos(ms, x=0.0, y=0.0, z=0.0, vx=0.0, vy=0.0, vz=0.0):
    return SimpleNamespace(get_type=lambda: "LOCAL_POSITION_NED", time_boot_ms=ms, x=x, y=y, z=z, vx=vx, vy=vy,
                           vz=vz)


def hb(custom_mode, base_mode=ARMED):
    return SimpleNamespace(base_mode=base_mode, custom_mode=custom_mode, system_status=4)


def _decoder(clock):
    try:
        return StateDecoder(clock=clock)
    except TypeError:  # the decoder of before issue 10 had no clock (and no checks)
        return StateDecoder()


def test_a_flight_passes_the_plausibility_checks():
    """A fast but real flight: 1 kHz, 8 m/s, rates of 5 rad/s, a flip through pitch 90 deg (Euler singularity)."""
    clock = Clock()
    dec = _decoder(clock)
    for k in range(4000):
        t = k / 1000.0
        clock.t += 0.001
        assert dec.feed(att(1000 + k, math.sin(5 * t), 1.6 * math.sin(0.5 * t), math.atan2(math.sin(t), math.cos(t)),
                            5 * math.cos(5 * t), 0.8 * math.cos(0.5 * t), 1.0))
        assert dec.feed(pos(1000 + k, 8 * t, 2 * math.sin(t), -0.5 * t, 8.0, 2 * math.cos(t), -0.5))
    assert dec.rejected == 0


@pytest.mark.parametrize("wild, why", [
    (att(1001, roll=3.0), "attitude jump"),  # upside down 1 ms later
    (att(1001, p=400.0), "body rates beyond any vehicle"),
    (pos(1001, x=20.0), "position jump"),  # 20 m in 1 ms
    (pos(1001, vx=60.0), "velocity jump"),  # from standing, 60 m/s in 1 ms
    (att(0xFFFFFFF0), "clock jump"),  # issue 10: ended the mission at 4-8 s of 30
    (att(400), "clock went back"),
])
def test_an_implausible_state_is_refused_and_counted(wild, why):
    """c5da0f8 took every finite state: a wild ATTITUDE / LOCAL_POSITION_NED, or one time_boot_ms of 0xFFFFFFF0,
    steered the flight. Now each is refused (counted by reason) and the vehicle's next state is taken as usual."""
    clock = Clock()
    dec = _decoder(clock)
    assert dec.feed(att(1000)) and dec.feed(pos(1000))
    clock.t += 0.001
    assert not dec.feed(wild), f"{why} was taken"
    assert dec.rejected == 1 and dec.check.rejected == {why: 1}
    assert dec.att_ms == 1000 and dec.pos_ms == 1000 and dec.rpy_ned[0] == 0.0 and dec.pos_ned[0] == 0.0
    clock.t += 0.001
    assert dec.feed(att(1002)) and dec.feed(pos(1002)), "the vehicle's own clock goes on"


def test_the_clock_may_jump_as_far_as_the_wall_clock_went():
    clock = Clock()
    dec = _decoder(clock)
    assert dec.feed(att(1000))
    clock.t += 2.0  # a link that was down for 2 s (lockstep: a sim 100x faster than real time at most)
    assert dec.feed(att(3000))
    assert not dec.feed(att(3000 + 60_000)), "but not a minute ahead of where it was a moment ago"


def _believe(info, h):
    try:
        info.update(h, confirmed=True)
    except TypeError:  # before issue 10 every HEARTBEAT was believed
        info.update(h)


def test_a_mode_or_armed_change_needs_two_heartbeats():
    """c5da0f8 believed each HEARTBEAT at once: one spoofed AUTO/LOITER stopped the flight. Now the next HEARTBEAT
    must say it too (or the vehicle ACKed our own request for it)."""
    info = VehicleInfo(1, 1, "px4", 2)
    _believe(info, hb(OFFBOARD))
    info.update(hb(LOITER))
    assert info.custom_mode == OFFBOARD, "one HEARTBEAT changed the mode"
    info.update(hb(OFFBOARD))
    info.update(hb(LOITER, base_mode=1))
    assert info.armed and info.custom_mode == OFFBOARD, "one HEARTBEAT disarmed the vehicle"
    info.update(hb(LOITER))
    info.update(hb(LOITER))
    assert info.custom_mode == LOITER and info.armed, "two in a row: believed"
    info.assume(custom_mode=OFFBOARD)
    assert info.custom_mode == OFFBOARD
    now = [0.0]
    info.clock = lambda: now[0]
    info.update(hb(OFFBOARD))  # armed, at t = 0
    info.update(hb(OFFBOARD, base_mode=1))
    info.update(hb(OFFBOARD, base_mode=1))
    assert info.armed, "a disarm while HEARTBEATs still say armed (issue 23)"
    now[0] = 1.6  # QUIET_S without a HEARTBEAT saying armed
    info.update(hb(OFFBOARD, base_mode=1))
    assert not info.armed


def _session(cfg, info):
    from offboard.service.dialects import PX4Dialect
    from offboard.service.session import Console, Session

    link = SimpleNamespace(target=info)
    return Session(link, PX4Dialect(), cfg, SetpointEncoder(OutputMode.TORQUE, cfg.model), Console(True),
                   lambda: False, True, 0.001)


def test_a_loss_of_offboard_pauses_at_its_first_heartbeat_a_reentry_takes_two(cfg):
    """Two HEARTBEATs to believe a loss of offboard left the mission flying on, recorded, for up to a HEARTBEAT
    period of wall time after the autopilot took the vehicle: in lockstep seconds of vehicle time, and the paper
    mission's reference (3.4 m/s) ran 6-8 m away from the vehicle in hold. Pausing is the safe direction (a forged
    pair could always ask it), so the first HEARTBEAT saying "not offboard" pauses; entering still takes two."""
    info = VehicleInfo(1, 1, "px4", 2)
    info.update(hb(OFFBOARD), confirmed=True)
    s = _session(cfg, info)
    assert s.offboard_now()
    info.update(hb(LOITER))
    assert s.in_offboard() and not s.offboard_now(), "one HEARTBEAT saying hold pauses the mission"
    info.update(hb(OFFBOARD))  # (a forged one: the vehicle's own next HEARTBEAT says offboard)
    assert s.offboard_now(), "the vehicle's own HEARTBEAT: back in offboard, nothing was believed"
    info.update(hb(LOITER))
    info.update(hb(LOITER))
    assert not s.in_offboard() and not s.offboard_now()
    info.update(hb(OFFBOARD))
    assert not s.offboard_now(), "one HEARTBEAT saying offboard re-enters nothing"
    info.update(hb(OFFBOARD))
    assert s.offboard_now()


def ess(state):
    return SimpleNamespace(get_type=lambda: "EXTENDED_SYS_STATE", landed_state=state)


def test_a_disarm_or_a_crash_in_flight_is_lost(cfg):
    """c5da0f8 never looked at the armed state in flight: a vehicle that crashed and disarmed was "flown" to the end
    and reported completed. Now a (confirmed) disarm, or ON_GROUND after IN_AIR, ends the flight as lost."""
    from offboard.service.link import VehicleLost

    now = [0.0]
    info = VehicleInfo(1, 1, "px4", 2, clock=lambda: now[0])
    info.update(hb(OFFBOARD), confirmed=True)
    s = _session(cfg, info)
    s.decoder.clock = lambda: now[0]
    s.decoder.feed(ess(1))  # on the ground at offboard entry: fine
    s.check_in_flight()
    s.decoder.feed(ess(2))
    s.decoder.feed(ess(2))
    s.check_in_flight()
    s.decoder.feed(ess(1))
    s.check_in_flight()  # one report: not yet
    s.decoder.feed(ess(1))
    s.check_in_flight()  # two, but IN_AIR was said 0 s ago (issue 23: believed after QUIET_S without it)
    now[0] = 1.6
    s.decoder.feed(ess(1))
    with pytest.raises(VehicleLost, match="on the ground in flight"):
        s.check_in_flight()
    info.update(hb(OFFBOARD, base_mode=1))
    info.update(hb(OFFBOARD, base_mode=1))
    with pytest.raises(VehicleLost, match="disarmed in flight"):
        s.check_in_flight()


def test_a_non_finite_output_never_reaches_the_wire(cfg):
    for mode in OutputMode:
        enc = SetpointEncoder(mode, cfg.model)
        out = ControlOutput()
        out.thrust_N = math.nan
        out.torque_N_m[:] = [math.inf, 0.0, 0.0]
        out.desired_euler_rad[:] = [math.nan, 0.0, 0.0]
        out.euler_rate_command_rad_s[:] = [math.nan, 1e9, 0.0]
        sp = enc.encode(10, out, VehicleState())
        values = [sp.thrust01, *(sp.q_wxyz or sp.rates_frd_rad_s or sp.torque_frd01)]
        assert all(math.isfinite(v) for v in values), (mode, sp)
        assert sp.thrust01 == pytest.approx(enc.hover01) and enc.nonfinite == 1
        out.thrust_N, out.euler_rate_command_rad_s[:] = 20.0, [0.0, 1e9, 0.0]
        out.torque_N_m[:], out.desired_euler_rad[:] = 0.0, 0.0
        sp = enc.encode(11, out, VehicleState())
        if mode is OutputMode.RATES:
            assert max(abs(v) for v in sp.rates_frd_rad_s) <= 30.0, "absurd rates are clamped"


# ------------------------------------------------------------------------------------------ memory and disk bounds
def _fill(rec, n, seed=0):
    rng = np.random.default_rng(seed)
    ep, ea = rng.normal(0, 0.05, (n, 3)), rng.normal(0, 0.01, (n, 3))
    sat, step = rng.random((n, 4)) < 0.05, 50_000 + rng.integers(0, 50_000, n)
    out = ControlOutput()
    ins = out.internals
    st, ref = VehicleState(), Reference()
    for k in range(n):
        ins.position_error_m[:] = ep[k]
        ins.attitude_error_rad[:] = ea[k]
        out.saturated[:] = sat[k]
        ins.neurons[:] = (21 - k // 10000, 5 + k % 3)
        rec.add((k % 40000) * 0.001, st, ref, out, int(step[k]))  # (the clock restarts: two re-entries)
    return out


def test_bounded_and_full_recorders_agree(cfg, tmp_path):
    """The same steps through a full and a bounded recorder: the same summary (the step-time quantiles within their
    1 % histogram bins) and byte for byte the same controller.csv; the bounded one holds one chunk at most."""
    from offboard.recorder import CHUNK_STEPS

    n = 3 * CHUNK_STEPS + 123
    out = ControlOutput()
    full = FlightRecorder(n, 10, lambda: out.internals)
    _fill(full, n)
    bounded = FlightRecorder(0, 10, lambda: out.internals, spool=tmp_path / "part.csv", cfg=cfg)
    _fill(bounded, n)
    assert len(bounded.t) == CHUNK_STEPS and len(bounded.log) <= 256
    run = RunInfo("x", cfg, 40.0, 0.001)
    a = summarize(full.result(run, completed=True))
    b_res = bounded.result(run, completed=True)
    b = summarize(b_res)
    qa, qb = a.pop("step_time_us"), b.pop("step_time_us")
    for key in ("median", "p99"):
        assert qb[key] == pytest.approx(qa[key], rel=0.011), key
    assert qb["max"] == qa["max"]
    _assert_close(a, b)
    write_run(full.result(run, completed=True), tmp_path / "full")
    write_run(b_res, tmp_path / "bounded")
    assert (tmp_path / "full" / "controller.csv").read_bytes() == (tmp_path / "bounded" / "controller.csv").read_bytes()


def _assert_close(a, b, path=""):
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            if k not in ("commit", "wall_s"):
                _assert_close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, float):
        assert b == pytest.approx(a, rel=1e-9, abs=1e-15), path
    elif isinstance(a, list):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_close(x, y, f"{path}[{i}]")
    else:
        assert a == b, path


def _rss_bytes() -> int:
    """Resident memory, after handing the allocator's free heap back to the OS (glibc keeps freed memory, e.g. this
    test's own large inputs, wherever small live blocks pin the heap's top: that is not the recorder holding it)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # not glibc: the raw figure
        pass
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096


def _held_bytes(rec) -> int:
    return sum(a.nbytes for a in (rec.t, rec.e_pos, rec.e_att, rec.sat, rec.neurons, rec.step_ns, rec.log))


def test_the_bounded_recorder_memory_is_flat(cfg, tmp_path):
    """What a bounded recorder holds after 20,000 steps and after 100,000 more is the same, and so (within a MB of
    allocator noise) is the process's memory; a full recorder grows by ~200 bytes a step (here ~20 MB)."""
    out = ControlOutput()
    rec = FlightRecorder(0, 10, lambda: out.internals, spool=tmp_path / "part.csv", cfg=cfg)
    _fill(rec, 20_000, seed=1)
    held, rss = _held_bytes(rec), _rss_bytes()
    _fill(rec, 100_000, seed=2)
    assert _held_bytes(rec) == held
    grew = _rss_bytes() - rss
    assert grew < 2 << 20, f"grew {grew / 1e6:.1f} MB over 100,000 steps"
    res = rec.result(RunInfo("x", cfg, 120.0, 0.001), completed=True)
    assert res.metrics.n == 120_000 and rec.rows_written == 12_000
    full = FlightRecorder(1, 10, lambda: out.internals)
    _fill(full, 20_000, seed=1)
    held = _held_bytes(full)
    _fill(full, 100_000, seed=2)
    assert _held_bytes(full) - held > 10 << 20, "(the unbounded recorder does grow: the test can tell)"


def test_the_tlog_is_capped_and_rotated(tmp_path):
    from pymavlink import mavutil

    from offboard.service.tlog import TlogWriter

    from hostile import M, frame

    enc = M.MAVLink(None)
    w = TlogWriter(tmp_path / "flight.tlog", max_bytes=1 << 20)
    for k in range(60_000):  # ~3 MB of ATTITUDE
        w.write(frame(enc.attitude_encode(k, 0.1, 0.2, 0.3, 0, 0, 0), 1, 1, k), t_unix_s=1.7e9 + k * 1e-3)
    w.close()
    total = sum(p.stat().st_size for p in tmp_path.glob("flight.tlog*"))
    assert total <= 1 << 20 and w.rotations >= 4
    for name in ("flight.tlog.1", "flight.tlog"):
        log = mavutil.mavlink_connection(str(tmp_path / name))
        times = []
        while (m := log.recv_match(type="ATTITUDE")) is not None:
            times.append(m.time_boot_ms)
        assert times and times == sorted(times), name
    assert times[-1] == 59_999, "the newest traffic is kept"


def test_the_loop_says_when_it_cannot_keep_up(cfg):
    """The loop acts on the newest state; when it skips more than 5 % of them it says so (once per 5 s window), and
    it says what the link ignored meanwhile."""
    from offboard.mission import builtin_mission
    from offboard.service import flight as flight_module
    from offboard.service.flight import FlightLoop, FlightOutputs

    said = []
    counters = {"foreign_datagrams": 0, "foreign_addresses": 0, "junk_datagrams": 0, "bad_frames": 0,
                "truncated_datagrams": 0, "unknown_messages": 0, "other_ids": 0}
    link = SimpleNamespace(counters=counters, unsigned_rejected=0)
    from offboard.service.latency import LatencyCompensator

    session = SimpleNamespace(cfg=cfg, period_s=0.001, lockstep=False, link=link, decoder=StateDecoder(),
                              say=said.append, latency=LatencyCompensator(cfg, "attitude", lockstep=False),
                              encoder=SimpleNamespace(mode="attitude"))
    rec = SimpleNamespace(n=0)
    loop = FlightLoop(session, None, builtin_mission("hover"), FlightOutputs(rec), 10.0)
    loop._seen = loop._counts()
    rec.n, session.decoder.skipped = 1000, 900  # stepped 1000 of 1900 fresh states
    counters["foreign_datagrams"], counters["foreign_addresses"] = 5000, 3
    loop._monitor()
    assert loop.rate_warnings == 1 and any("cannot keep up" in m and "1000 of 1900" in m for m in said), said
    assert any("ignored 5000 datagrams" in m for m in said), said
    said.clear()
    rec.n += 1000  # a good window: nothing to say
    loop._monitor()
    assert said == [] and flight_module.SKIPPED_WARN_FRACTION == 0.05


class _ReferenceCheck:
    """StateCheck as it was written before issue 11's lean version: attitude_problem / position_problem on the
    previous values, the clock read for the rule and again on acceptance."""

    def __init__(self, max_step_ms, clock):
        from offboard.service import plausibility as P

        self.P, self.max_step_ms, self.clock = P, float(max_step_ms), clock
        self.last_ms, self.last_vals, self.latest_ms, self.latest_wall_s, self.rejected = {}, {}, -1, 0.0, {}

    def judge(self, kind, time_ms, vals):
        P, time_ms = self.P, int(time_ms)
        last, why = self.last_ms.get(kind), None
        if last is not None and time_ms < last:
            why = "clock went back"
        elif self.latest_ms >= 0 and time_ms - self.latest_ms > \
                self.max_step_ms + P.MAX_CLOCK_RATE * (max(0.0, self.clock() - self.latest_wall_s) * 1000.0):
            why = "clock jump"  # (wall_ms = max(0, clock() - latest_wall_s) * 1000, then the bound, as it was)
        else:
            dt_s = 0.0 if last is None else (time_ms - last) / 1000.0
            check = P.attitude_problem if kind == "ATTITUDE" else P.position_problem
            why = check(vals, self.last_vals.get(kind), dt_s)
        if why is not None:
            self.rejected[why] = self.rejected.get(why, 0) + 1
            return False
        self.last_ms[kind], self.last_vals[kind] = time_ms, vals
        self.latest_ms = max(self.latest_ms, time_ms)
        self.latest_wall_s = self.clock()
        return True


def test_the_lean_check_gives_the_reference_verdicts():
    """Issue 11: StateCheck keeps the last quaternion and speed and reads the clock once; for the same inputs it
    accepts and refuses exactly what attitude_problem / position_problem and the clock rule do, reason for reason."""
    import random

    from offboard.service.plausibility import StateCheck

    rng = random.Random(31)
    for trial in range(40):
        clock = Clock()
        lean, ref = StateCheck(250.0, clock), _ReferenceCheck(250.0, clock)
        ms = {"ATTITUDE": 1000, "LOCAL_POSITION_NED": 1000}
        state = {"ATTITUDE": [0.0] * 6, "LOCAL_POSITION_NED": [0.0] * 6}
        for k in range(400):
            kind = rng.choice(("ATTITUDE", "LOCAL_POSITION_NED"))
            clock.t += rng.choice((0.0, 0.0005, 0.001, 0.01, 0.5))
            ms[kind] += rng.choice((0, 1, 1, 1, 5, -3, 400, 70_000))
            v = state[kind]
            for i in range(6):  # mostly small moves, now and then a wild one
                v[i] += rng.gauss(0.0, 0.002) if rng.random() < 0.95 else rng.choice(
                    (3.0, -60.0, 1e7, float("nan"), float("inf"), 400.0))
                if not math.isfinite(v[i]) or abs(v[i]) > 1e6:
                    v[i] = v[i] if rng.random() < 0.5 else 0.0
            vals = tuple(v)
            assert lean.judge(kind, ms[kind], vals) == ref.judge(kind, ms[kind], vals), (trial, k, kind, vals)
        assert lean.rejected == ref.rejected and lean.last_ms == ref.last_ms and lean.latest_ms == ref.latest_ms
        assert len(lean.rejected) >= 3, "several reasons were tried"


def test_the_attitude_bound_shortcut_gives_the_exact_verdict():
    """Issue 11: StateCheck skips the quaternions when |d roll| + |d pitch| + |d yaw| is within the limit (a bound of
    the rotation angle). Pairs of attitudes about the limit apart, and the yaw wrapping at +-pi (a large bound, a
    small rotation), get attitude_problem's verdict; both verdicts occur, and the wrap is accepted."""
    import random

    from offboard.service import plausibility as P

    rng = random.Random(32)
    verdicts = set()
    for k in range(4000):
        prev = (rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-math.pi, math.pi))
        step = rng.uniform(0.0, 0.5) * rng.choice((1.0, 0.5, 0.1))
        d = [rng.gauss(0.0, 1.0) for _ in range(3)]
        n = math.sqrt(sum(c * c for c in d))
        cur = [prev[i] + step * d[i] / n for i in range(3)]
        if k % 4 == 0:  # the same heading written across the wrap
            cur[2] = prev[2] - math.copysign(2.0 * math.pi, prev[2])
        vals = (*cur, 0.0, 0.0, 0.0)
        check = P.StateCheck(250.0, Clock())
        assert check.judge("ATTITUDE", 1000, (*prev, 0.0, 0.0, 0.0))
        got = check.judge("ATTITUDE", 1001, vals)
        want = P.attitude_problem(vals, (*prev, 0.0, 0.0, 0.0), 0.001) is None
        assert got == want, (k, prev, cur)
        verdicts.add(got)
        if k % 4 == 0 and step < 0.1:
            assert got, "a small rotation across the yaw wrap is accepted"
    assert verdicts == {True, False}


def test_a_vehicle_armed_when_found_is_refused_not_taken_over():
    """Started over a flying vehicle (one a killed service left in GUIDED_NOGPS), the preflight was granted the mode
    and the arm and spooled it at thrust 0.05 into the ground at 6.2 m/s (ArduCopter SITL, docs/results/sitl.md
    "Faults"): an armed vehicle is refused before any command, with what to do; a disarmed one goes on."""
    from offboard.service.dialects import ArduPilotDialect, PX4Dialect
    from offboard.service.link import LinkError

    guided_nogps = 20
    info = VehicleInfo(1, 1, "ardupilot", 2)
    info.update(hb(guided_nogps), confirmed=True)
    with pytest.raises(LinkError, match=r"already armed \(mode GUIDED_NOGPS\).*no one sending it setpoints"):
        ArduPilotDialect().refuse_armed(info)
    info.update(hb(OFFBOARD), confirmed=True)
    with pytest.raises(LinkError, match="already armed"):
        PX4Dialect().refuse_armed(info)
    info.update(hb(guided_nogps, base_mode=1), confirmed=True)
    assert ArduPilotDialect().refuse_armed(info) is None


def test_the_service_heartbeat_is_due_each_second_of_the_wall_or_the_vehicle_clock(cfg, monkeypatch):
    """ArduCopter's GCS failsafe sees a killed service only by its HEARTBEATs stopping; a SITL at x5 times them out
    on its own clock, so one goes every second of either clock, whichever comes first (none in lockstep)."""
    from offboard.service import session as session_mod

    info = VehicleInfo(1, 1, "ardupilot", 2)
    s = _session(cfg, info)
    sent = []
    s.link = SimpleNamespace(target=info, mav=SimpleNamespace(heartbeat_send=lambda *a: sent.append(a)))
    s.heartbeat()
    assert sent == [], "lockstep sends none"
    s.lockstep = False
    wall = [10.0]
    monkeypatch.setattr(session_mod.time, "monotonic", lambda: wall[0])
    s.heartbeat()  # no state yet: the wall decides
    s.decoder.att_ms = 50_000
    s.heartbeat()  # the first state: the vehicle's clock is due at once
    s.decoder.att_ms = 50_900
    wall[0] = 10.5
    s.heartbeat()  # neither clock has run a second
    s.decoder.att_ms = 51_000  # a second of the vehicle's (0.2 s of the wall at x5)
    s.heartbeat()
    wall[0] = 11.6  # a second of the wall, the vehicle's clock stopped (a reboot sets it back)
    s.decoder.att_ms = 100
    s.heartbeat()
    assert len(sent) == 4
    assert sent[0][:2] == (session_mod.M.MAV_TYPE_ONBOARD_CONTROLLER, session_mod.M.MAV_AUTOPILOT_INVALID)
