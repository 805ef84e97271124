"""Stock autopilot dynamics (issue 9): the rotors behind (4) (allocation, saturation, lag, thrust curve), the PX4 and
ArduCopter stock inner loops in normalised torque, the [simbridge] inner_loop profile and its parameters, and
lockstep advancing on setpoints a mode ignores. The flights of the airframe files through these loops are in
tests/test_stock_flights.py."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from offboard.config import ConfigError, load_config
from offboard.mavlink.protocol import M
from offboard.model.plant import PlantParams, QuadrotorPlant
from offboard.model.rotors import effectiveness, normalised_torque_authority, thrust_command
from simbridge.autopilot import make_autopilot
from simbridge.options import STIFF_LOOP_PARAMS, STOCK_PARAMS, BridgeOptions
from simbridge.stock_loops import ArduCopterStockLoop, PX4StockLoop, sqrt_controller
from simbridge.vehicle import SimVehicle

ROOT = Path(__file__).resolve().parents[1]
AIRFRAMES = ROOT / "configs" / "airframes"


def _x500(**model):
    cfg = load_config(AIRFRAMES / "x500_autopilot.toml")
    return dataclasses.replace(cfg.model, **model)


def _plant(**model) -> QuadrotorPlant:
    return QuadrotorPlant(PlantParams.from_model(_x500(**model)), np.zeros(12))


# ------------------------------------------------------------------------------------------------------- rotors

@pytest.mark.parametrize("layout", ["x", "plus"])
def test_effectiveness_is_invertible_and_decoupled(layout):
    B = effectiveness(layout, 0.2, 0.02)
    G = B @ B.T
    np.testing.assert_allclose(G - np.diag(np.diag(G)), 0.0, atol=1e-12)  # rows orthogonal: no cross-coupling
    assert np.linalg.matrix_rank(B) == 4


def test_rotors_give_the_demand_when_nothing_saturates_and_the_mixer_knows_the_curve():
    plant = _plant(motor_time_constant_s=0.0, rotor_thrust_curve=np.array([0.0, 0.33, 0.67]), thrust_model_factor=0.67)
    f, tq = plant._through_rotors(20.2, np.array([0.5, -0.3, 0.05]))
    assert f == pytest.approx(20.2, rel=1e-9)
    np.testing.assert_allclose(tq, [0.5, -0.3, 0.05], rtol=1e-9)


def test_torque_authority_shrinks_near_full_thrust_and_near_idle():
    plant = _plant(motor_time_constant_s=0.0)
    roll = {}
    for f in (1.0, 17.1, 33.0):
        _, tq = plant._through_rotors(f, np.array([5.0, 0.0, 0.0]))  # far more roll than any collective gives
        roll[f] = tq[0]
    # mid collective: one side at full thrust, the other at idle (the curve's 2.25 %): docs/airframes.md "2.908 with idle"
    assert roll[17.1] == pytest.approx(2 * 0.174 * 8.5475 * (1 - 0.0225), rel=1e-6)
    assert roll[1.0] < 0.2  # near idle almost nothing is left (no airmode: the collective is not raised)
    # near full thrust roll comes first (PX4 mixAirmodeDisabled: thrust is reduced to unsaturate): the thrust yields
    f, tq = plant._through_rotors(33.0, np.array([5.0, 0.0, 0.0]))
    assert tq[0] == pytest.approx(roll[17.1], rel=1e-6) and f < 20.0
    # yaw cannot lower the collective: its authority shrinks near full thrust (0.223 N m at hover, docs 1.2)
    yaw = {f: plant._through_rotors(f, np.array([0.0, 0.0, 1.0]))[1][2] for f in (20.2, 33.0)}
    assert yaw[20.2] == pytest.approx(0.2234, abs=2e-3) and yaw[33.0] < 0.1 * yaw[20.2]
    # yaw comes last: with roll taking a rotor's range, yaw is cut, roll is not
    _, tq = plant._through_rotors(17.1, np.array([2.5, 0.0, 0.2]))
    assert tq[0] == pytest.approx(2.5, rel=0.03) and 0.0 <= tq[2] < 0.2  # (the curve is linearised to 3 %)


def test_rotor_lag_is_first_order_per_rotor_and_the_thrust_curve_bends_the_command():
    plant = _plant(motor_time_constant_s=0.025)
    plant._through_rotors(10.0, np.zeros(3))  # starts at the first command
    f = [plant._through_rotors(30.0, np.zeros(3))[0] for _ in range(25)]  # one time constant of 1 ms steps
    u0, u1 = thrust_command(10.0 / 34.19, 0.67), thrust_command(30.0 / 34.19, 0.67)
    u = u1 + (u0 - u1) * math.exp(-1.0)
    curve = plant.params.rotor_thrust_curve
    assert f[-1] == pytest.approx(34.19 * (curve[0] + curve[1] * u + curve[2] * u * u), rel=1e-6)
    assert f[0] < f[-1] < 30.0


def test_x500_thrust_model_factor_fits_its_curve():
    """The x500 file's THR_MDL_FAC 0.67 linearises (0.15 + 0.85 u)^2 to within 3 % of full thrust."""
    cfg = load_config(AIRFRAMES / "x500_autopilot.toml")
    u = np.linspace(0, 1, 101)
    c, f = cfg.model.rotor_thrust_curve, cfg.model.thrust_model_factor
    np.testing.assert_allclose(c[0] + c[1] * u + c[2] * u * u, (0.15 + 0.85 * u) ** 2, atol=1e-12)
    assert np.max(np.abs((c[0] + c[1] * u + c[2] * u * u) - ((1 - f) * u + f * u * u))) < 0.03


def test_normalised_torque_authority_follows_each_autopilots_mixer_normalisation():
    # PX4 quad X: roll 1 moves each of the four rotors by 1/sqrt(2) of its range; yaw 1 by all of it
    a = normalised_torque_authority("x", 0.174, 0.016, 8.5475, "px4")
    np.testing.assert_allclose(a, [4 * 0.174 * 8.5475 / math.sqrt(2)] * 2 + [4 * 0.016 * 8.5475])
    # ArduCopter "+": factors of 0.5, so roll 1 = one motor up half its range, the opposite down half
    a = normalised_torque_authority("plus", 0.35, 0.0175, 18.85, "ardupilot")
    np.testing.assert_allclose(a, [0.35 * 18.85] * 2 + [2 * 0.0175 * 18.85])


def test_rotor_config_is_checked():
    with pytest.raises(ConfigError, match="rotor_layout"):
        load_config(AIRFRAMES / "x500_autopilot.toml", ["model.rotor_layout=hexa"])
    with pytest.raises(ConfigError, match="rotor_thrust_curve"):
        load_config(AIRFRAMES / "x500_autopilot.toml", ["model.rotor_thrust_curve=[0.0, 1.0, 0.5]"])


def test_paper_frame_has_no_rotors_and_the_stiff_profile(cfg):
    assert cfg.model.rotor_layout == "none" and cfg.simbridge.inner_loop == "stiff"
    for name in ("x500", "sih", "ardupilot_quad"):  # the frame files: the stock loop, actuators one lag per channel
        c = load_config(AIRFRAMES / f"{name}.toml")
        assert c.model.rotor_layout == "none" and c.simbridge.inner_loop == "stock"
        c = load_config(AIRFRAMES / f"{name}_autopilot.toml")  # through the autopilot: its mixer and rotors too
        assert c.model.rotor_layout in ("x", "plus") and c.simbridge.inner_loop == "stock"


# ------------------------------------------------------------------------------------------------ stock loops

def test_sqrt_controller_is_linear_near_zero_and_square_root_beyond():
    assert sqrt_controller(0.1, 4.5, 9.6, 0.0) == pytest.approx(0.45)
    big = sqrt_controller(2.0, 4.5, 9.6, 0.0)
    assert big == pytest.approx(math.sqrt(2 * 9.6 * (2.0 - 9.6 / 4.5 ** 2 / 2)))
    assert sqrt_controller(-2.0, 4.5, 9.6, 0.0) == pytest.approx(-big)
    assert sqrt_controller(0.001, 4.5, 9.6, 0.001) == pytest.approx(0.001 / 0.001 * 0.001 * 4.5)


def _autopilot(frame: str, personality: str, **params):
    cfg = load_config(AIRFRAMES / frame)
    return make_autopilot(SimVehicle(cfg, disturbance=False), BridgeOptions(personality=personality, params=params),
                          log=lambda text: None)


@pytest.mark.parametrize("personality, cls", [("px4", PX4StockLoop), ("ardupilot", ArduCopterStockLoop)])
def test_airframes_get_the_stock_loop_with_the_autopilots_defaults(personality, cls):
    ap = _autopilot("x500_autopilot.toml", personality)
    assert isinstance(ap.att, cls)
    for name, (value, _) in STOCK_PARAMS[personality].items():
        assert ap.param(name) == value, name
    assert not STIFF_LOOP_PARAMS - set(STOCK_PARAMS[personality]) & set(ap.params)  # no SIM_RATE_BW_* left
    if personality == "px4":
        assert (ap.param("MC_ROLL_P"), ap.param("MC_ROLLRATE_P"), ap.param("MC_ROLLRATE_K")) == (4.0, 0.15, 1.0)
    else:
        assert (ap.param("ATC_ANG_RLL_P"), ap.param("ATC_RAT_RLL_P")) == (4.5, 0.135)


def test_px4_rate_loop_is_the_parallel_form_with_k_in_normalised_torque():
    ap = _autopilot("x500_autopilot.toml", "px4", MC_ROLLRATE_K=2.0, MC_ROLLRATE_D=0.0, MC_YAW_TQ_CUTOFF=0.0)
    att = ap.att
    euler, rates = np.zeros(3), np.zeros(3)
    tq = att.rates_to_torque(euler, rates, np.array([0.5, 0.0, 0.0]), 0.001)
    # first step: K P e (the integral starts at 0), times the mixer's N m per unit, as the paper's tau_phi
    assert att.last_torque_norm[0] == pytest.approx(2.0 * 0.15 * 0.5)
    assert tq[0] == pytest.approx(2.0 * 0.15 * 0.5 * att.authority[0], rel=1e-9)
    assert att.integral[0] == pytest.approx(2.0 * 0.2 * 0.5 * 0.001 * (1 - (0.5 / math.radians(400)) ** 2))
    for _ in range(5000):  # the integrator stops at MC_RR_INT_LIM
        att.rates_to_torque(euler, rates, np.array([0.5, 0.0, 0.0]), 0.001)
    assert att.integral[0] == pytest.approx(0.3)
    # saturated: normalised torque at most 1
    att.rates_to_torque(euler, rates, np.array([30.0, 0.0, 0.0]), 0.001)
    assert att.last_torque_norm[0] == 1.0


def test_stock_parameters_are_settable_over_mavlink_and_rebuild_the_loop():
    ap = _autopilot("sih_autopilot.toml", "px4")
    enc, parser = M.MAVLink(None, 255, 190), M.MAVLink(None, 1, 1)

    def param_set(name, value):
        (msg,) = parser.parse_buffer(enc.param_set_encode(1, 1, name.encode(), value, 0).pack(enc))
        ap.handle(msg)
        (reply,) = [m for m in ap.outbox if m.get_type() == "PARAM_VALUE"]
        ap.outbox.clear()
        return reply.param_value

    assert param_set("MC_PITCHRATE_P", 0.3) == pytest.approx(0.3)
    assert ap.att.rate.p[1] == pytest.approx(0.3)
    assert param_set("MC_ROLLRATE_K", 9.0) == pytest.approx(1.0)  # outside PX4's 0.01 .. 5: refused
    assert ap.counters["params_rejected"] == 1


def test_stiff_profile_is_kept_for_the_paper_frame(cfg):
    ap = make_autopilot(SimVehicle(cfg, disturbance=False), BridgeOptions(), log=lambda text: None)
    assert type(ap.att).__name__ == "AttitudeRateController"
    assert (ap.param("MC_ROLL_P"), ap.param("SIM_RATE_BW_RP")) == (60.0, 200.0)


# ---------------------------------------------------------------------------------------- lockstep, ignored mode

def test_a_setpoint_the_mode_ignores_still_ticks_the_lockstep_clock(cfg):
    ap = make_autopilot(SimVehicle(cfg, disturbance=False), BridgeOptions(personality="ardupilot"),
                        log=lambda text: None)
    enc, parser = M.MAVLink(None, 255, 190), M.MAVLink(None, 1, 1)

    def sat(q, thrust, target=1):
        (msg,) = parser.parse_buffer(enc.set_attitude_target_encode(0, target, 1, 0, q, 0, 0, 0, thrust).pack(enc))
        return ap.handle(msg)

    assert ap.mode_name() == "STABILIZE"  # not guided: ArduCopter ignores SET_ATTITUDE_TARGET
    assert sat([1, 0, 0, 0], 0.5) is True
    assert ap.counters["setpoints_ignored_mode"] == 1 and ap.counters["setpoints_accepted"] == 0
    assert sat([math.nan, 0, 0, 0], 0.5) is False  # not well formed: no tick
    assert sat([1, 0, 0, 0], 0.5, target=7) is False  # not for this vehicle: no tick
    assert ap.counters["setpoints_ignored_mode"] == 2 and ap.counters["setpoints_other_target"] == 1
