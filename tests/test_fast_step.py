"""The cascade at its own fast step between estimates (issue 19: [estimator] fast_step_hz, delay_s, blend_s):
offboard/control/estimator.py FastStepFrontEnd, wired offline by offboard.sim."""

from __future__ import annotations

import numpy as np

from offboard.config import load_config
from offboard.control.estimator import FastStepFrontEnd, PointMass
from offboard.control.types import ControlOutput, Internals, Reference, VehicleState
from offboard.model.plant import PlantParams, QuadrotorPlant
from offboard.model.predict import TORQUE_INPUTS, StatePredictorKernel
from offboard.model.scenario import NoDisturbance
from offboard.paths import CONFIG_DIR
from offboard.sim import fast_step_front_end, run_simulation


class _Recording:
    """A controller that issues a fixed schedule of outputs and keeps the states it was given."""

    name = "ssnn-appc"

    def __init__(self, outputs):
        self.outputs, self.seen, self.k = outputs, [], 0

    def reset(self):
        self.k = 0

    def update(self, t_s, state, ref):
        self.seen.append((t_s, state.to_vector()))
        out = self.outputs[self.k % len(self.outputs)]
        self.k += 1
        return out

    def internals(self):
        return Internals()


def _out(f, tq):
    return ControlOutput(thrust_N=f, torque_N_m=np.array(tq, float), desired_euler_rad=np.zeros(3))


def _plant_and_predictor(lag_s: float):
    cfg = load_config(CONFIG_DIR / "paper.toml", [f"plant.motor_time_constant_s={lag_s}",
                                                   f"model.motor_time_constant_s={lag_s}"])
    x0 = np.zeros(12)
    x0[2] = 5.0
    plant = QuadrotorPlant(PlantParams.from_model(cfg.plant), x0, 0.001, NoDisturbance())
    return cfg, plant, StatePredictorKernel(PlantParams.from_model(cfg.model), TORQUE_INPUTS)


def test_between_estimates_the_controller_sees_the_true_state_the_held_outputs_made():
    """No noise, a perfect model: the state predicted at each fast step from one estimate taken 20 ms earlier, and
    5 ms old, is the plant's own state then (to the integrators' difference), not the estimate held."""
    for lag in (0.0, 0.025):
        cfg, plant, predict = _plant_and_predictor(lag)
        outs = [_out(21.0, [0.02, -0.01, 0.003]), _out(18.0, [-0.03, 0.02, 0.0]), _out(20.5, [0.01, 0.01, -0.002])]
        inner = _Recording(outs)
        fs = FastStepFrontEnd(inner, predict, delay_s=0.005, motor_time_constant_s=lag, step_s=0.004)
        ref, st, truth, est = Reference(), VehicleState(), {}, {}
        out = fs.update(0.0, st.set_from_vector(plant.x), ref)  # the first estimate (its 5 ms past: unknown)
        est[0] = plant.x.copy()
        for k in range(121):  # 0.12 s: an estimate every 20 ms (5 ms old), a controller step every 4 ms
            t = round(k * 0.001, 9)
            truth[k] = plant.x.copy()
            if k % 20 == 5:  # between two fast steps: taken as it comes, used from the next step
                fs.measure(t, st.set_from_vector(truth[k - 5]))
                est[k] = truth[k - 5]
            if k > 0 and k % 4 == 0:
                out = fs.predict_step(t, ref)
            plant.step(out.thrust_N, out.torque_N_m)
        assert len(inner.seen) == 31
        checked = [(int(round(t * 1000)), x) for t, x in inner.seen if t > 0.006]  # from the first full estimate
        worst_pred = max(np.max(np.abs(x - truth[k])[[2, 5, 6, 7, 8, 9, 10, 11]]) for k, x in checked)
        # the same steps without the predictor: the newest estimate as it came (what the controller had before)
        worst_held = max(np.max(np.abs(est[max(kk for kk in est if kk <= k)] - truth[k])[[2, 5, 6, 7, 8, 9, 10, 11]])
                         for k, _ in checked)
        assert worst_held > 1e-3, (lag, worst_held)  # the test flies something the hold gets wrong
        # no lag: exact but for RK4 against the plant's integrator; lag: the rows' mean of the lag (a 4 ms mean)
        assert worst_pred < (1e-6 if lag == 0.0 else 0.03 * worst_held), (lag, worst_pred, worst_held)


def test_the_blend_moves_the_prediction_only_part_of_the_way_to_a_new_estimate():
    cfg, plant, predict = _plant_and_predictor(0.0)
    inner = _Recording([_out(cfg.model.mass_kg * cfg.model.gravity_m_s2, [0.0, 0.0, 0.0])])
    fs = FastStepFrontEnd(inner, predict, blend_s=(0.05, 0.0),
                          body=PointMass(cfg.model.mass_kg, cfg.model.gravity_m_s2))
    st, ref = VehicleState(), Reference()
    st.position_m[:] = [0.0, 0.0, 5.0]
    fs.update(0.0, st, ref)
    st.position_m[:] = [0.1, 0.0, 5.0]  # a 10 cm step in the estimate, 20 ms later
    st.euler_rad[:] = [0.01, 0.0, 0.0]
    fs.update(0.02, st, ref)
    t, x = inner.seen[-1]
    g = -np.expm1(-0.02 / 0.05)
    assert abs(x[0] - g * 0.1) < 1e-6 and 0.02 < x[0] < 0.05
    assert abs(x[6] - 0.01) < 1e-12  # attitude taken as it comes (blend 0)


def test_the_option_is_off_by_default_and_only_wraps_the_appc_cascade():
    cfg = load_config(CONFIG_DIR / "airframes" / "x500.toml")
    assert cfg.estimator.fast_step_hz == 0.0 and cfg.estimator.delay_s == 0.0
    from offboard.control.registry import make_controller
    c = make_controller("ssnn-appc", cfg)
    assert fast_step_front_end(c, cfg) is c
    on = load_config(CONFIG_DIR / "airframes" / "x500.toml", ["estimator.fast_step_hz=250"])
    assert isinstance(fast_step_front_end(make_controller("ssnn-appc", on), on), FastStepFrontEnd)
    p = make_controller("px4-pos", on)
    assert fast_step_front_end(p, on) is p


def test_offline_the_cascade_steps_at_its_own_rate_on_a_slow_stream():
    """x500, 50 Hz estimates, fast_step_hz 250: the controller's step times are 4 ms apart (never a step at an
    estimate's arrival in between), and the flight to 3 s is sane."""
    cfg = load_config(CONFIG_DIR / "airframes" / "x500.toml",
                      ["noise.state_rate_hz=50", "noise.jitter=0.3", "estimator.fast_step_hz=250",
                       "estimator.delay_s=0.005"])
    r = run_simulation(cfg, "ssnn-appc", duration_s=3.0, progress=False)
    t = np.asarray(r.time_s)
    gaps = np.round(np.diff(t), 6)
    assert set(gaps.tolist()) == {0.004}, sorted(set(gaps.tolist()))[:5]
    assert r.completed
