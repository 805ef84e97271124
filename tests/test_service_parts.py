"""The service's parts on their own, without processes: watchdog, dialects, the recorder shared with the offline
loop, the options' checks."""

from __future__ import annotations

import numpy as np
import pytest

from offboard.control.types import ControlOutput, Internals, Reference, VehicleState
from offboard.mavlink.protocol import CopterMode, PX4Mode
from offboard.recorder import LOG_COLUMNS, FlightRecorder, RunInfo
from offboard.service import ServiceOptions
from offboard.service.decoder import VehicleInfo
from offboard.service.dialects import ArduPilotDialect, PX4Dialect, dialect_for
from offboard.service.link import LinkError
from offboard.service.watchdog import Watchdog


class FakeClock:
    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_watchdog_says_what_went_quiet(cfg):
    clock = FakeClock()
    dog = Watchdog(7, cfg.service, clock)
    dog.check()
    clock.now += 0.5
    dog.heard("ATTITUDE")
    dog.heard("LOCAL_POSITION_NED")
    dog.check()
    for _ in range(20):  # ATTITUDE goes on, LOCAL_POSITION_NED stops
        clock.now += 0.1
        dog.heard("ATTITUDE")
        dog.heard("HEARTBEAT")
    with pytest.raises(LinkError, match="vehicle 7 lost: no LOCAL_POSITION_NED for 2.0 s"):
        dog.check()
    dog.heard("LOCAL_POSITION_NED")
    dog.check()
    clock.now += cfg.service.state_timeout_s + 0.1
    with pytest.raises(LinkError, match="no state message"):
        dog.check()
    dog.entered_offboard()
    dog.heard("HEARTBEAT")  # sent before the mode change, perhaps: not yet news about the mode
    assert not dog.heartbeat_since_offboard_entry()
    clock.now += 0.2
    dog.heard("HEARTBEAT")
    assert dog.heartbeat_since_offboard_entry()
    clock.now += cfg.service.heartbeat_timeout_s + 0.1
    for kind in ("ATTITUDE", "LOCAL_POSITION_NED"):
        dog.heard(kind)
    quiet_s = cfg.service.heartbeat_timeout_s + 0.1
    with pytest.raises(LinkError, match=f"vehicle 7 lost: no HEARTBEAT for {quiet_s:.1f} s"):
        dog.check()


def test_the_watchdog_excuses_the_services_own_busy_span(cfg):
    """A re-join's planning read nothing for 1.1 s on a loaded machine, and the lockstep vehicle (silent until
    stepped) was called lost the moment it ended; the span the service was busy is not the vehicle's silence."""
    clock = FakeClock()
    dog = Watchdog(7, cfg.service, clock)
    for kind in ("ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT"):
        dog.heard(kind)
    busy = clock.now
    clock.now += cfg.service.state_timeout_s + 0.5
    dog.excuse(busy)
    dog.check()
    clock.now += cfg.service.state_timeout_s + 0.1  # silent after it: lost as ever
    with pytest.raises(LinkError, match="no state message"):
        dog.check()


def test_dialects_name_and_recognise_their_modes():
    px4, ap = PX4Dialect(), ArduPilotDialect()
    assert px4.in_offboard(PX4Mode.OFFBOARD) and not px4.in_offboard(PX4Mode.AUTO_LOITER)
    assert px4.mode_name(PX4Mode.AUTO_LOITER) == "AUTO_LOITER" and px4.offboard_mode == "OFFBOARD"
    assert ap.in_offboard(CopterMode.GUIDED_NOGPS) and not ap.in_offboard(CopterMode.ALT_HOLD)
    assert ap.mode_name(CopterMode.ALT_HOLD) == "ALT_HOLD" and ap.offboard_mode == "GUIDED_NOGPS"
    assert isinstance(dialect_for(VehicleInfo(1, 1, "px4", 2)), PX4Dialect)
    assert isinstance(dialect_for(VehicleInfo(1, 1, "ardupilot", 2)), ArduPilotDialect)
    with pytest.raises(LinkError, match="neither PX4 nor ArduPilot"):
        dialect_for(VehicleInfo(3, 1, "generic", 2))


def test_the_recorder_grows_and_judges_finiteness(cfg):
    calls = []

    def internals():
        calls.append(1)
        return out.internals

    out = ControlOutput()
    rec = FlightRecorder(4, 3, internals)  # a hint far too small: it grows, never drops a step
    for k in range(10):
        out.internals.position_error_m[:] = k
        rec.add(0.001 * k, VehicleState(), Reference(), out, 1000 + k)
    assert rec.n == 10 and rec.rows == 4 and len(calls) == 4 and rec.last_t_s == pytest.approx(0.009)
    res = rec.result(RunInfo("x", cfg, 0.01, 0.001), completed=True, extra={"a": 1})
    assert res.log.shape == (4, len(LOG_COLUMNS)) and list(res.step_time_ns) == list(range(1000, 1010))
    np.testing.assert_array_equal(res.position_error_m[:, 0], np.arange(10))
    d_true = [LOG_COLUMNS.index(f"d_true_{a}") for a in ("x", "psi")]
    assert np.isnan(res.log[:, d_true]).all(), "no truth over MAVLink: d_true is NaN ..."
    assert not res.nonfinite and res.extra == {"a": 1}, "... and that is not a non-finite value"
    out.internals.rho[0] = np.inf
    rec.add(0.01, VehicleState(), Reference(), out, 0)
    rec.add(0.011, VehicleState(), Reference(), out, 0)
    rec.add(0.012, VehicleState(), Reference(), out, 0)
    assert rec.result(RunInfo("x", cfg, 0.02, 0.001), completed=True).nonfinite
    truth = FlightRecorder(2, 1, lambda: Internals(), truth=lambda t, o: np.full(6, t))
    truth.add(0.5, VehicleState(), Reference(), ControlOutput(), 0)
    assert (truth.log[0, d_true] == 0.5).all()


@pytest.mark.parametrize("bounded", [False, True])
def test_the_service_recorder_logs_on_the_flight_clock_at_its_stated_rate(cfg, tmp_path, bounded):
    """controller.csv at 100 Hz of the flight's clock, whatever the loop's step rate: a 1 kHz stretch, a jittery
    200 Hz one, a stall (a step every 35 ms: one row a step, never a made-up one), then a re-entry that restarts
    the clock at 0 (rows again from there). A row-every-10th-step recorder would give 20 Hz on the 200 Hz stretch."""
    out = ControlOutput()
    spool = {"spool": tmp_path / "c.csv", "cfg": cfg} if bounded else {}
    rec = FlightRecorder(0, 10, lambda: out.internals, log_period_s=0.01, **spool)
    rng = np.random.default_rng(3)
    t = list(np.arange(0, 1000) * 0.001)  # 0 .. 0.999 s at 1 kHz
    t += list(1.0 + np.arange(200) * 0.005 + rng.uniform(0, 0.002, 200))  # 1 .. 2 s at ~200 Hz, jittered
    t += list(2.0 + np.arange(1, 11) * 0.035)  # a stall: 35 ms between steps
    t += list(np.arange(0, 300) * 0.001)  # re-entry: the reference clock starts again
    for k, tk in enumerate(t):
        rec.add(float(tk), VehicleState(), Reference(), out, k)
    res = rec.result(RunInfo("x", cfg, 3.0, 0.001), completed=True)
    logged = np.loadtxt(tmp_path / "c.csv", delimiter=",", skiprows=1, usecols=0) if bounded else res.log[:, 0]
    first, jittery, stall, again = (logged[:100], logged[100:200], logged[200:210], logged[210:])
    np.testing.assert_allclose(first, np.arange(100) * 0.01, atol=1e-12)  # the multiples themselves
    assert len(jittery) == 100 and np.all(np.floor(jittery * 100 + 1e-6) == np.arange(100, 200))  # one a bin
    np.testing.assert_allclose(stall, 2.0 + np.arange(1, 11) * 0.035)
    assert len(again) == 30 and again[0] == 0.0


def test_a_log_period_must_be_positive():
    with pytest.raises(ValueError, match="log_period_s"):
        FlightRecorder(0, 10, lambda: None, log_period_s=0.0)


def test_the_bounded_recorder_writes_what_np_savetxt_writes(cfg, tmp_path):
    """Issue 11: the spooled controller.csv rows are formatted in one go; the text is np.savetxt's (%.9g, ","),
    NaN, infinities, -0.0, tiny and huge values included."""
    import io

    out = ControlOutput()
    rec = FlightRecorder(0, 1, lambda: out.internals, spool=tmp_path / "c.csv", cfg=cfg)
    from offboard.recorder import log_row

    rng, rows = np.random.default_rng(5), []
    for k in range(40):
        out.internals.rho[:] = rng.standard_normal(6) * 10.0 ** rng.integers(-300, 300, 6)
        out.internals.eps[:] = (np.nan, np.inf, -np.inf, -0.0, 0.0, 1e-320)
        out.thrust_N = float(rng.standard_normal())
        rec.add(0.001 * k, VehicleState(), Reference(), out, k)
        rows.append(log_row(0.001 * k, VehicleState(), Reference(), out, np.full(6, np.nan)))
    rec.result(RunInfo("x", cfg, 0.04, 0.001), completed=True)
    want = io.StringIO()
    np.savetxt(want, np.array(rows), delimiter=",", fmt="%.9g")
    assert (tmp_path / "c.csv").read_text().split("\n", 1)[1] == want.getvalue()


def test_the_bounded_recorder_spools_bytes_in_flight_and_text_after(cfg, tmp_path):
    """Issue 11: in flight the rows go to a binary spool (``.f64``, their float64 bytes: no text formatting in the
    loop); the result turns it into controller.csv's text and deletes it; discard deletes both."""
    from offboard.recorder import LOG_CHUNK_ROWS, LOG_COLUMNS

    out = ControlOutput()
    rec = FlightRecorder(0, 1, lambda: out.internals, spool=tmp_path / "c.csv", cfg=cfg)
    for k in range(3 * LOG_CHUNK_ROWS + 5):
        out.thrust_N = 0.5 * k
        rec.add(0.001 * k, VehicleState(), Reference(), out, k)
    binary = tmp_path / "c.csv.f64"
    assert not (tmp_path / "c.csv").exists()
    assert binary.stat().st_size == 3 * LOG_CHUNK_ROWS * len(LOG_COLUMNS) * 8
    rec.result(RunInfo("x", cfg, 0.05, 0.001), completed=True)
    assert not binary.exists()
    lines = (tmp_path / "c.csv").read_text().splitlines()
    assert lines[0].split(",") == LOG_COLUMNS and len(lines) == 1 + 3 * LOG_CHUNK_ROWS + 5
    assert float(lines[-1].split(",")[LOG_COLUMNS.index("thrust_N")]) == 0.5 * (3 * LOG_CHUNK_ROWS + 4)
    gone = FlightRecorder(0, 1, lambda: out.internals, spool=tmp_path / "d.csv", cfg=cfg)
    for k in range(LOG_CHUNK_ROWS + 1):
        gone.add(0.001 * k, VehicleState(), Reference(), out, k)
    gone.discard()
    assert not (tmp_path / "d.csv").exists() and not (tmp_path / "d.csv.f64").exists()


@pytest.mark.parametrize("opts, problem", [
    (ServiceOptions(output="thrust"), "--output must be one of attitude, rates, torque"),
    (ServiceOptions(control_rate_hz=0), "--control-rate must be in (0, 10000] Hz"),
    (ServiceOptions(duration_s=-1), "--duration must be > 0"),
    (ServiceOptions(output="torque", duration_s=5, control_rate_hz=500), None),
])
def test_options_are_checked_before_anything_opens(opts, problem):
    assert opts.problem() == problem
