"""The latency path of issue 10, without wall clocks: the delay estimator on given time stamps, the predictor against
the plant, the compensator's horizon, and delayed flights in one process (tests/latency_loop.py), where the delay is
counted in steps of one clock. Plus TIMESYNC as simbridge answers it (both personalities), and one short real-time
flight over a delayed link whose assertions are lower bounds the delay itself guarantees, at any load."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from latency_loop import delayed_flight
from offboard.config import load_config
from offboard.control.types import ControlOutput, VehicleState
from offboard.model.plant import PlantParams, QuadrotorPlant
from offboard.model.predict import ATTITUDE_INPUTS, INPUT_WIDTH, TORQUE_INPUTS, StatePredictorKernel
from offboard.service.latency import CommandHistory, DelayEstimator, LatencyCompensator
from offboard.service.setpoints import OutputMode
from conftest import PAPER
from service_procs import Proc, free_port

X0 = np.array([1.0, 2.0, 3.0, 0.5, -0.2, 0.1, 0.1, -0.05, 0.3, 0.2, 0.1, -0.1])


def _estimator_with_states(delay_s: float, n: int = 100, t0: float = 500.0) -> DelayEstimator:
    est = DelayEstimator(window_s=2.0, max_s=0.1, timesync_rate_hz=10.0)
    for k in range(n):  # 1 kHz states, each read delay_s after its time stamp (vehicle clock = ours - t0)
        est.on_state(k, t0 + k / 1000.0 + delay_s)
    return est


def test_the_excess_is_the_lateness_over_the_windows_fastest_state():
    est = _estimator_with_states(0.003)
    assert est.excess_s == pytest.approx(0.0, abs=1e-12) and est.floor_s == 0.0
    est.on_state(100, 500.0 + 0.100 + 0.003 + 0.007)  # one state 7 ms later than the others
    assert est.excess_s == pytest.approx(0.007, abs=1e-9) and est.delay_s == pytest.approx(0.007, abs=1e-9)
    est.on_state(101, 500.0 + 0.101 + 0.003)
    assert est.excess_s == pytest.approx(0.0, abs=1e-9)
    # the window forgets: after 2 s of slower states (4 ms later), they are the new floor of the offsets
    for k in range(102, 2200):
        est.on_state(k, 500.0 + k / 1000.0 + 0.007)
    assert est.excess_s == pytest.approx(0.0, abs=1e-9)
    assert est.sample_time_s(2199) == pytest.approx(500.0 + 2.199 + 0.007)
    assert est.reanchors == 0


def test_a_jump_of_the_vehicle_clock_beyond_the_cap_is_not_a_delay():
    est = _estimator_with_states(0.002)
    est.on_state(100, 500.0 + 0.100 + 0.002 + 0.5)  # the vehicle's clock fell 0.5 s behind (a sim's overrun)
    assert est.reanchors == 1 and est.excess_s == 0.0
    est.on_state(101, 500.0 + 0.101 + 0.002 + 0.5)
    assert est.excess_s == pytest.approx(0.0, abs=1e-9)


def test_timesync_gives_the_floor_and_only_our_own_answers_count():
    est = _estimator_with_states(0.020)
    ts1 = est.request_due(600.0)
    assert ts1 == int(600.0 * 1e9) and est.request_due(600.05) is None, "10 Hz: not again within 0.1 s"
    assert est.request_due(600.1) is not None and est.timesync_sent == 2
    assert not est.on_timesync(0, ts1, 600.04), "a request (tc1 = 0) is not an answer"
    assert not est.on_timesync(123, ts1 + 1, 600.04), "an answer to a request we did not send"
    assert est.on_timesync(int(700.02e9), ts1, 600.04)  # the vehicle's clock is 100 s ahead of ours
    assert not est.on_timesync(int(700.02e9), ts1, 600.05), "each request is answered once"
    assert est.rtt_s == pytest.approx(0.04) and est.floor_s == pytest.approx(0.02)
    assert est.clock_offset_s == pytest.approx(100.0, abs=1e-6)
    assert est.delay_s == pytest.approx(0.02 + est.excess_s)
    r = est.report()
    assert r["timesync_answers"] == 1 and r["rtt_ms"] == pytest.approx(40.0) and r["floor_ms"] == pytest.approx(20.0)
    json.dumps(r, allow_nan=False)
    assert DelayEstimator(timesync_rate_hz=0.0).request_due(0.0) is None, "0 Hz: no TIMESYNC at all"


@pytest.fixture(scope="module")
def params(cfg):
    return PlantParams.from_model(cfg.model)


def _schedule(n: int, step_s: float, seed: int = 1):
    rng = np.random.default_rng(seed)
    times = np.arange(n) * step_s
    inputs = np.zeros((n, INPUT_WIDTH))
    inputs[:, 0] = 20.0 + rng.normal(size=n)
    inputs[:, 1:4] = rng.normal(size=(n, 3))
    inputs[:, 4:7] = X0[6:9]
    return times, inputs


def test_predicting_forward_by_d_is_the_plant_integrated_by_d(params):
    """Torque inputs: the prediction over d = 40 ms is the plant's own RK4 under the same held inputs, here changing
    every 0.5 ms (sub-steps of 0.5 ms), to rounding."""
    times, inputs = _schedule(80, 0.0005)
    plant = QuadrotorPlant(params, X0, 0.0005)
    for row in inputs:
        plant.step(row[0], row[1:4])
    out = np.empty(12)
    kernel = StatePredictorKernel(params, TORQUE_INPUTS, max_step_s=0.0005)
    assert kernel(X0, 0.0, 0.04, times, inputs, len(times), np.zeros(6), out) == 80
    np.testing.assert_allclose(out, plant.x, rtol=0, atol=1e-12)
    # a row in effect from before t0 and a horizon ending mid-row: the plant over the same pieces
    plant = QuadrotorPlant(params, X0, 0.0005)
    for row in inputs[3:10]:
        plant.step(row[0], row[1:4])
    kernel(X0, 0.0016, 0.0051, times, inputs, len(times), np.zeros(6), out)
    assert float(np.max(np.abs(out - plant.x))) < 1e-4, "within a half sub-step's worth of the pieces"
    assert kernel(X0, 0.01, 0.01, times, inputs, len(times), np.zeros(6), out) == 0 and np.array_equal(out, X0)


def test_attitude_inputs_fly_the_thrust_along_the_commanded_attitude(params):
    """Attitude inputs: with the vehicle held at the commanded attitude (no rates, no torque) the prediction is the
    plant; a constant d adds exactly what it adds to the plant."""
    x0 = X0.copy()
    x0[9:12] = 0.0
    times, inputs = _schedule(40, 0.001)
    d = np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0])

    class Const:
        def __call__(self, t):
            return d

    plant = QuadrotorPlant(params, x0, 0.001, Const())
    for row in inputs:
        plant.step(row[0], np.zeros(3))
    out = np.empty(12)
    StatePredictorKernel(params, ATTITUDE_INPUTS)(x0, 0.0, 0.04, times, inputs, 40, d, out)
    np.testing.assert_allclose(out, plant.x, rtol=0, atol=1e-12)


def test_the_history_keeps_the_schedule_in_order_and_bounded():
    h = CommandHistory(rows=8)
    out = ControlOutput()
    for k in range(20):
        out.thrust_N = float(k)
        h.add(k * 0.001, out)
    assert h.n <= 8 and h.inputs[h.n - 1, 0] == 19.0 and np.all(np.diff(h.times[:h.n]) > 0)
    assert h.since(0.0185) == h.n - 2 and h.since(-1.0) == 0
    h.add(0.0, out)  # a time before the last (the floor shrank) stays in order
    assert h.times[h.n - 1] == h.times[h.n - 2]


def _fed(cfg, mode=OutputMode.TORQUE, lockstep=False, delay_s=0.02, rtt_s=0.04, sets=()):
    if sets:
        cfg = load_config(PAPER, list(sets))
    comp = LatencyCompensator(cfg, mode, lockstep)
    est, out = comp.estimator, ControlOutput()
    out.thrust_N = cfg.model.mass_kg * cfg.model.gravity_m_s2
    for k in range(200):
        now = 50.0 + k / 1000.0 + delay_s
        est.on_state(k, now)
        comp.sent(now, out)
    if rtt_s is not None:
        ts1 = est.request_due(now)
        est.on_timesync(10**9, ts1, now + rtt_s)
    return comp, now


def test_the_horizon_is_the_state_age_plus_the_setpoints_way_back(cfg):
    comp, now = _fed(cfg)
    st = VehicleState.from_vector(X0)
    h = comp.prepare(st, 199, now)
    assert h == pytest.approx(0.04, abs=1e-9), "20 ms up + 20 ms down"
    assert not np.allclose(comp.state.position_m, st.position_m)
    np.testing.assert_allclose(comp.state.position_m, X0[0:3] + 0.04 * X0[3:6], atol=2e-3)
    assert comp.report()["steps_predicted"] == 1
    late = comp.prepare(st, 199, now + 0.5)  # a state read very late: the horizon stops at the cap
    assert late == pytest.approx(0.1) and comp.capped == 1


def test_a_position_older_than_its_attitude_is_brought_to_its_time(cfg):
    """A vehicle that streams LOCAL_POSITION_NED slower than ATTITUDE: the position (stamped 15 ms before the
    attitude) is predicted over its own 15 ms more, the attitude only over the horizon."""
    comp, now = _fed(cfg)
    st = VehicleState.from_vector(X0)
    h = comp.prepare(st, 199, now, position_ms=184)
    ref = np.empty(12)
    est, hist = comp.estimator, comp.history
    s_p, s_t = est.sample_time_s(184), est.sample_time_s(199)
    caught_up = X0.copy()
    comp.kernel(X0, s_p, s_t, hist.times[:hist.n], hist.inputs[:hist.n], hist.n, comp.d, ref)
    caught_up[0:6] = ref[0:6]  # position and velocity at the attitude's time; the attitude as measured
    comp.kernel(caught_up, s_t, s_t + h, hist.times[:hist.n], hist.inputs[:hist.n], hist.n, comp.d, ref)
    np.testing.assert_allclose(comp.state.to_vector(), ref, rtol=0, atol=1e-12)
    assert float(np.linalg.norm(ref[0:3] - X0[0:3])) > float(np.linalg.norm(0.04 * X0[3:6])) + 1e-3, \
        "the position moved over its own lag too, not only over the horizon"
    assert comp.report()["position_catch_ups"] == 1


@pytest.mark.parametrize("lockstep, sets", [(True, ()), (False, ("service.latency_compensation=off",))])
def test_lockstep_and_off_predict_nothing(cfg, lockstep, sets):
    comp, now = _fed(cfg, lockstep=lockstep, sets=sets)
    assert not comp.enabled and comp.prepare(VehicleState.from_vector(X0), 199, now) == 0.0
    assert comp.report()["compensation"] == ("lockstep" if lockstep else "off")


def test_no_delay_means_no_prediction(cfg):
    """A link without delay (the states' offsets all equal, TIMESYNC round trip 0): horizon 0, the state untouched:
    the compensated flight is the uncompensated one."""
    comp, now = _fed(cfg, delay_s=0.0, rtt_s=0.0)
    assert comp.prepare(VehicleState.from_vector(X0), 199, now) == 0.0 and comp.steps == 0


def test_the_residual_learns_a_disturbance_the_model_does_not_know(cfg, params):
    d = np.array([0.8, -0.5, 0.3, 0.2, -0.1, 0.05])

    class Const:
        def __call__(self, t):
            return d

    comp = LatencyCompensator(cfg, OutputMode.TORQUE, lockstep=False)
    plant = QuadrotorPlant(params, X0, 0.001, Const())
    out, st = ControlOutput(), VehicleState()
    out.thrust_N = 19.0
    for k in range(2000):  # 2 s, no delay but a 5 ms floor: each state is predicted
        now = 10.0 + k / 1000.0
        comp.estimator.on_state(k, now)
        if k == 0:
            comp.estimator.on_timesync(1, comp.estimator.request_due(now), now + 0.01)
        st.set_from_vector(plant.x)
        comp.prepare(st, k, now)
        comp.sent(now, out)
        plant.step(out.thrust_N, np.zeros(3))
    np.testing.assert_allclose(comp.d, d, atol=0.02)


@pytest.mark.slow
def test_a_delayed_link_diverges_without_compensation_and_tracks_with_it(cfg):
    """20 ms each way (a loop delay of 40 ms), counted in steps: with the paper's envelope law the torque output
    diverges before the jump uncompensated, and tracks through the jump at t = 30 s compensated, as the clean flight
    does. With paper.toml's containment (envelope.py) the uncompensated flight is held, four times less accurate
    (measured: 0.090 m RMS over 10-30 s, max 0.42 m, against 0.022 m compensated)."""
    law = ["envelope.contain_ratio=0", "envelope.saturated_floor_m=0", "controller.saturation_allocation=direction"]
    off = delayed_flight(load_config(PAPER, ["service.latency_compensation=off"] + law), "torque", 20, 25.0)
    assert not off["bounded"], "without compensation the 40 ms loop delay loses the vehicle"
    held = delayed_flight(load_config(PAPER, ["service.latency_compensation=off"]), "torque", 20, 25.0)
    assert held["bounded"] and held["max_after_1s"] < 1.0 and held["rms_10_30"] > 2 * 0.0222, held
    on = delayed_flight(cfg, "torque", 20, 34.0)
    assert on["bounded"] and on["max_after_1s"] < 1.0, on
    assert on["rms_10_30"] == pytest.approx(0.0222, rel=0.1)
    assert on["latency"]["horizon_mean_ms"] == pytest.approx(40.0, abs=0.5)


@pytest.mark.slow
def test_attitude_output_over_a_delayed_link_tracks_with_compensation(cfg):
    on = delayed_flight(cfg, "attitude", 20, 34.0)
    assert on["bounded"] and on["max_after_1s"] < 1.0, on
    assert on["rms_10_30"] == pytest.approx(0.0215, rel=0.1)


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_simbridge_answers_timesync_as_the_autopilots_do(personality):
    from simbridge.testing import SimbridgeProcess

    with SimbridgeProcess(["--lockstep", "--personality", personality]) as sb:
        sb.conn.mav.timesync_send(0, 987654321)
        m = sb.recv("TIMESYNC", 5.0, condition=lambda m: m.ts1 == 987654321)
        assert m is not None and m.tc1 > 0, "tc1 = its clock (ns), ts1 echoed"
        sb.conn.mav.timesync_send(5, 111)  # an answer addressed to nobody: not answered again
        assert sb.recv("TIMESYNC", 1.0, condition=lambda m: m.ts1 == 111) is None


def test_a_real_time_flight_measures_the_delay_of_its_link(tmp_path):
    """4 s in real time over a link that delays every datagram 20 ms each way. The delay only adds, so the bounds
    below hold at any load: every TIMESYNC round trip is at least 40 ms, every state at least 20 ms old."""
    out = tmp_path / "run"
    args = ["--sim", "--udp", free_port(), "--output", "attitude", "--duration", 4, "--out", out, "--no-zenoh",
            "--quiet", "--sim-args=--delay-ms 20"]
    with Proc("offboard", args, tmp_path, "service", timeout_s=240) as svc:
        code = svc.wait()
    assert code == 0, svc.stderr[-3000:]
    lat = json.loads((out / "summary.json").read_text())["latency"]
    assert lat["compensation"] == "predict" and lat["timesync_answers"] >= 10
    assert lat["rtt_ms"] >= 40.0 and lat["floor_ms"] >= 20.0
    assert lat["delay_mean_ms"] >= 20.0 and lat["horizon_mean_ms"] >= 40.0 and lat["steps_predicted"] > 0
    assert all(v is None or math.isfinite(v) for v in lat.values() if not isinstance(v, (list, str)))


def test_the_predictors_warm_up_changes_nothing():
    """LatencyCompensator.warm_up (issue 11: the kernel compiled before the flight) predicts on a throwaway history:
    the compensator's own history, residual and counts stay as they were."""
    from conftest import PAPER
    from offboard.service.latency import LatencyCompensator
    from offboard.service.setpoints import OutputMode

    lat = LatencyCompensator(load_config(PAPER), OutputMode.TORQUE, lockstep=False)
    assert lat.enabled
    lat.warm_up()
    assert lat.history.n == 0 and lat.steps == 0 and not lat.d.any() and not lat.state.position_m.any()
