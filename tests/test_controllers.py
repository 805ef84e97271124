"""Every controller through the same contract (as RotorPy tests its controllers), and the cascade's edges:
start-up, the disturbance jump at t = 30 s, saturation, non-finite input."""

import math

import numpy as np
import pytest

from offboard.config import replace
from offboard.control.types import ControlOutput, Reference, VehicleState
from offboard.control.registry import CONTROLLERS, make_controller
from offboard.model.scenario import PaperReference, initial_state
from offboard.sim import run_simulation


def reference(t_s: float) -> Reference:
    return PaperReference().sample(t_s, Reference())


def _state(x):
    return VehicleState.from_vector(np.asarray(x, dtype=float))


def _finite_within_limits(out: ControlOutput, cfg):
    assert math.isfinite(out.thrust_N) and np.all(np.isfinite(out.torque_N_m))
    assert math.isfinite(out.thrust_demand_N) and np.all(np.isfinite(out.torque_demand_N_m))
    assert abs(out.thrust_N) <= cfg.model.thrust_max_N
    assert np.all(np.abs(out.torque_N_m) <= cfg.model.torque_max_N_m)
    ins = out.internals
    for name in ("rho", "eps", "delta_u", "d_hat", "position_error_m", "attitude_error_rad"):
        assert np.all(np.isfinite(getattr(ins, name))), name


@pytest.mark.parametrize("name", CONTROLLERS)
def test_contract(cfg, name):
    ctrl = make_controller(name, cfg)
    assert ctrl.name == name
    x0 = initial_state(cfg.scenario)
    ref = reference(0.0)
    first = ctrl.update(0.0, _state(x0), ref)
    snapshot = (first.thrust_N, first.torque_N_m.copy(), first.desired_euler_rad.copy())
    _finite_within_limits(first, cfg)
    for k in range(1, 50):
        out = ctrl.update(k * 0.001, _state(x0), reference(k * 0.001))
        _finite_within_limits(out, cfg)
    ctrl.reset()
    again = ctrl.update(0.0, _state(x0), reference(0.0))
    assert again.thrust_N == snapshot[0]
    np.testing.assert_array_equal(again.torque_N_m, snapshot[1])
    np.testing.assert_array_equal(again.desired_euler_rad, snapshot[2])


@pytest.mark.parametrize("name", ["ssnn-appc", "rbf", "none"])
def test_startup_step(cfg, name):
    ctrl = make_controller(name, cfg)
    out = ctrl.update(0.0, _state(initial_state(cfg.scenario)), reference(0.0))
    ins = out.internals
    np.testing.assert_allclose(ins.rho, cfg.envelope.rho0)  # rho(0) = rho_0
    assert np.all(ctrl.filter_p.xi == 0) and np.all(ctrl.filter_a.xi == 0)  # hat z(0) = z(0)
    np.testing.assert_allclose(ins.position_error_m, [-1.0, 1.0, 0.0])
    assert ins.attitude_error_rad[2] == pytest.approx(-math.pi / 4, abs=1e-12)


@pytest.mark.parametrize("phi, theta, psi, thrust", [(0.1, -0.2, 0.0, 25.0), (-0.4, 0.3, 0.7, 18.0),
                                                     (0.0, 0.0, -2.5, 19.6), (0.6, 0.5, 3.0, 40.0)])
def test_attitude_extraction_inverts_37(phi, theta, psi, thrust):
    """(38) applied to u of (37) gives back the attitude and thrust."""
    from offboard.control.attitude import extract_attitude

    m, g = 2.0, 9.8
    u = np.array([(math.cos(phi) * math.sin(theta) * math.cos(psi) + math.sin(phi) * math.sin(psi)) * thrust / m,
                  (math.cos(phi) * math.sin(theta) * math.sin(psi) - math.sin(phi) * math.cos(psi)) * thrust / m,
                  math.cos(phi) * math.cos(theta) * thrust / m - g])
    out = np.zeros(3)
    tau_f = extract_attitude(u, psi, m, g, 0.5, out)
    assert tau_f == pytest.approx(thrust, rel=1e-12)
    np.testing.assert_allclose(out, [phi, theta, psi], atol=1e-12)


def test_attitude_extraction_guards():
    from offboard.control.attitude import extract_attitude

    out = np.zeros(3)
    tau_f = extract_attitude(np.array([0.0, 0.0, -50.0]), 0.0, 2.0, 9.8, 0.5, out)  # free-fall demand
    assert tau_f == pytest.approx(2.0 * 0.5) and np.all(out == 0)
    tau_f = extract_attitude(np.array([math.nan, 1.0, 0.0]), 0.0, 2.0, 9.8, 0.5, out)
    assert not math.isfinite(tau_f)  # NaN demand propagates to the cascade's non-finite fallback, not hidden here


def test_nonfinite_measurement_is_held_not_learned(cfg):
    ctrl = make_controller("ssnn-appc", cfg)
    x0 = initial_state(cfg.scenario)
    for k in range(20):
        ctrl.update(k * 0.001, _state(x0), reference(k * 0.001))
    W_before = ctrl.nn_p.W.copy()
    bad = x0.copy()
    bad[4] = math.nan
    out = ctrl.update(0.02, _state(bad), reference(0.02))
    assert out.thrust_N == pytest.approx(cfg.model.mass_kg * cfg.model.gravity_m_s2)
    assert np.all(out.torque_N_m == 0) and out.internals.nonfinite_events == 1
    np.testing.assert_array_equal(ctrl.nn_p.W, W_before)
    out = ctrl.update(0.021, _state(x0), reference(0.021))
    _finite_within_limits(out, cfg)
    assert np.all(np.isfinite(ctrl.nn_p.W)) and np.all(np.isfinite(ctrl.filter_p.state))


def test_hard_saturation_never_produces_nan(cfg):
    """Limits far below what the scenario needs: tracking fails, but every output stays finite, within the
    limits, and every saturated step and envelope violation is counted."""
    tight = replace(cfg, model__thrust_max_N=21.0, model__torque_max_N_m=[2.0, 2.0, 4.0])
    r = run_simulation(tight, "ssnn-appc", 5.0, progress=False)
    assert r.completed and not r.nonfinite and r.nonfinite_events == 0
    assert r.saturated.any(axis=1).mean() > 0.5
    assert np.all(np.isfinite(r.log))
    cols = {n: i for i, n in enumerate(__import__("offboard.sim", fromlist=["LOG_COLUMNS"]).LOG_COLUMNS)}
    assert np.all(np.abs(r.log[:, cols["thrust_N"]]) <= 21.0)
    assert np.all(np.abs(r.log[:, cols["torque_phi"]]) <= 2.0)
    assert r.log[:, cols["delta_u_phi"]].max() > 0, "the envelope auxiliary (19) responded"
    assert np.all(np.isfinite(r.log[:, cols["eps_x"]]))


def test_disturbance_jump_is_ridden_through(cfg):
    """Around t = 30 s (the mutation of (65)) the paper configuration stays inside the envelope."""
    r = run_simulation(cfg, "ssnn-appc", 34.0, progress=False)
    assert r.completed and not r.nonfinite
    t = r.time_s
    win = (t >= 29.5) & (t < 34.0)
    assert r.violations.sum() == 0
    assert r.saturated[win].any(), "the jump drives the inputs into saturation (docs/design.md §5: exercise it)"
    e = np.linalg.norm(r.position_error_m[win], axis=1)
    assert e.max() < 0.1


# ---- the kernels' named argument bundles (control/bundles.py)

def test_cascade_arguments_come_from_the_bundles_in_field_order(cfg):
    """The compiled step is handed the controller's own memory, no copies: each array of a bundle is passed itself,
    or (issue 11) as the buffer it is a view of (``bundles.carve``: one argument per buffer, rebuilt at constant
    offsets), and the parameters as one packed array for all value bundles; the bundles in the kernel's order."""
    from offboard.control.cascade import _CASCADE_STEP as entry

    ctrl = make_controller("ssnn-appc", cfg)
    bound = ctrl._step
    params = bound.source.split("(", 1)[1].split(")", 1)[0].split(", ")
    n_call = len(entry.leading) + sum(len(entry.types[p]._fields) for p in entry.per_call)  # passed at each call
    assert params[:len(entry.leading)] == entry.leading and entry.per_call == ("x",)
    assert params[len(entry.leading):n_call] == [f"x__{f}" for f in entry.types["x"]._fields]
    args = dict(zip(params[n_call:], bound.args))
    assert len(args) == len(bound.args) < 16, "63 arguments before issue 11"
    buffers = [a for n, a in args.items() if n.startswith("_h")]
    for arr in (ctrl.filter_p.zhat, ctrl.filter_a.zhat, ctrl.nn_a.W, ctrl.nn_p.n_arr, ctrl.envelope.violations,
                ctrl.envelope.rho, ctrl.out.torque_N_m, ctrl.out.internals.position_error_m):
        assert sum(np.shares_memory(arr, b) for b in buffers) == 1
    assert args["s__o__saturated"] is ctrl.out.saturated
    par = args["_values"]
    assert par.dtype == float and par[0:3].tolist() == list(cfg.controller.kp1)  # kp1 leads CascadeParams (its position_virtual)
    body = bound.source.split("\n")[1]
    at = 0
    for p in entry.bundle_params:  # the bundles in the kernel's parameter order (ValueError otherwise)
        at = body.index(f"_{entry.types[p].__name__}(", at) + 1


def test_the_kernel_writes_the_controllers_own_arrays(cfg):
    """Through the buffers, a step writes the arrays the controller shows (outputs, internals, states)."""
    ctrl = make_controller("ssnn-appc", cfg)
    st, ref = VehicleState(), Reference()
    st.position_m[:] = (7.0, 1.0, 0.0)
    out = ctrl.update(0.0, st, ref)
    assert out.internals.position_error_m.tolist() == [7.0, 1.0, 0.0]
    assert np.any(out.torque_demand_N_m != 0.0) and np.any(ctrl.filter_p.zhat != 0.0)
    assert np.any(ctrl.envelope.rho != 0.0) and ctrl.nn_p.n_arr[0] == ctrl.nn_p.n > 0


def test_bind_takes_bundles_by_name_and_checks_them(cfg):
    """A bundle in the wrong parameter, a missing one or a wrongly typed field is an error, not wrong physics."""
    from offboard.control import ssnn

    nn = make_controller("ssnn-appc", cfg).nn_p
    entry = ssnn._UPDATE
    entry.bind(a=nn.arrays, g=nn.gains, s=nn.structure)
    with pytest.raises(TypeError, match="NetworkGains"):
        entry.bind(a=nn.arrays, g=nn.structure, s=nn.gains)  # two parameter bundles swapped
    with pytest.raises(TypeError, match="bind"):
        entry.bind(a=nn.arrays, g=nn.gains)
    with pytest.raises(TypeError, match="n_min"):
        entry.bind(a=nn.arrays, g=nn.gains, s=nn.structure._replace(n_min=2.5))
    with pytest.raises(TypeError, match="ndarray"):
        entry.bind(a=nn.arrays._replace(W=nn.W.tolist()), g=nn.gains, s=nn.structure)


def test_value_bundles_round_trip_exactly(cfg):
    """Ints, bools and floats of a value bundle reach the kernel as they were (packed into float64 on the way)."""
    from offboard.control import bundles as B
    from offboard.control.ssnn import NetworkStructure

    s = make_controller("rbf", cfg).nn_p.structure
    packed, layout = B._pack(s, NetworkStructure)
    rebuilt = eval(B._unpack_expr("p", NetworkStructure, layout, "NetworkStructure"),
                   {"p": packed, "NetworkStructure": NetworkStructure})
    assert rebuilt == s and [type(v) for v in rebuilt] == [type(v) for v in s]
    assert s.use_network is True and s.revise is False  # rbf: a network, but no revision


def test_nested_value_bundles_round_trip_exactly(cfg):
    """A value bundle of value bundles (CascadeParams' LoopGains) packs depth first and is rebuilt as it was."""
    from offboard.control import bundles as B
    from offboard.control.cascade import CascadeParams, LoopGains

    par = make_controller("ssnn-appc", cfg).params
    packed, layout = B._pack(par, CascadeParams)
    assert B._size(layout) == packed.size and packed[:3].tolist() == list(cfg.controller.kp1)
    names = {CascadeParams: "CP", LoopGains: "LG"}
    rebuilt = eval(B._unpack_expr("p", CascadeParams, layout, "CP", 0, names.get),
                   {"p": packed, "CP": CascadeParams, "LG": LoopGains})
    assert rebuilt == par and type(rebuilt.attitude_law) is LoopGains
    assert rebuilt.attitude_law.zone == float(cfg.controller.linear_zone[3])
    with pytest.raises(TypeError, match="LoopGains"):
        B._pack(par._replace(position_law=tuple(par.position_law)), CascadeParams)
