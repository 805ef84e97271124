"""The airframe files (issue 8, "Airframes"): each loads, carries the values docs/airframes.md documents, starts on
the ground at the origin, and flies the built-in missions tracked offline; the x500 file flies figure8 over MAVLink
against simbridge from the ground to the autopilot's LAND and a disarm. Also the two knobs they need: the plant's
motor lag and the per-channel disturbance scale, and simbridge's inner loop fitted to a lagging frame."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from offboard.config import load_config, replace
from offboard.mission import BUILTIN_NAMES, load_mission, start_mission
from offboard.model.plant import PlantParams, QuadrotorPlant
from offboard.model.scenario import ChannelScaled, PaperDisturbance, disturbance, disturbance_from_config

from service_procs import Proc, free_port

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "airframes.md").read_text()
FRAMES = {"x500": "x500.toml", "sih": "sih.toml", "ardupilot-quad": "ardupilot_quad.toml"}

# docs/airframes.md, quoted or derived there: key -> (value, how the doc writes it). Sections 1.1/1.2 (x500),
# 2.1/2.2 (SIH), 3.1/3.2 (ArduPilot SITL "+").
DOCUMENTED = {
    "x500": dict(
        mass_kg=(2.064, "**2.064 kg**"), inertia_kg_m2=([0.02384, 0.02394, 0.04400], "[0.02384, 0.02394, 0.04400]"),
        gravity_m_s2=(9.8, "<gravity>0 0 -9.8</gravity>"), thrust_coeff_b=(8.54858e-6, "b = 8.54858e-6"),
        yaw_coeff_c=(1.368e-7, "**1.368e-7"), thrust_max_N=(34.19, "**34.19 N**"),
        torque_max_N_m=([2.43, 2.43, 0.223], "| roll/pitch torque at hover | **2.43 N m**"),
        rotor_inertia_kg_m2=(2.65e-5, "2.65e-5 kg m^2"), arm_length_m=(0.174, "l_x = l_y = 0.174 m"),
        motor_time_constant_s=(0.025, "<timeConstantDown>0.025</timeConstantDown>")),
    "sih": dict(
        mass_kg=(1.0, "SIH_MASS: ... default: 1.0"), inertia_kg_m2=([0.025, 0.025, 0.030], "0.025, 0.025, 0.030"),
        thrust_max_N=(20.0, "**20 N**"), torque_max_N_m=([1.96, 1.96, 0.196], "| yaw torque at hover | **0.196 N m**"),
        drag_position_K_N_s_m=([1.0, 1.0, 1.0], "K_p = [1.0, 1.0, 1.0]"),
        drag_attitude_K_N_m_s=([0.025, 0.025, 0.025], "K_a = [0.025, 0.025, 0.025]"),
        arm_length_m=(0.2, "SIH_L_ROLL ... "), rotor_inertia_kg_m2=(0.0, "J_r = 0 (SIH has no gyroscopic term)"),
        thrust_coeff_b=(5.0e-6, "b = T_MAX/ω_max² = 5.0e-6"), yaw_coeff_c=(1.0e-7, "c = Q_MAX/ω_max² = 1.0e-7"),
        motor_time_constant_s=(0.05, "SIH_T_TAU ... ")),
    "ardupilot-quad": dict(
        mass_kg=(3.0, "float mass = 3.0;"),
        inertia_kg_m2=([0.02297, 0.02297, 0.04594], "Jx = Jy = 0.02297, Jz = 0.04594"),
        gravity_m_s2=(9.80665, "GRAVITY_MSS = 9.80665"), thrust_max_N=(75.4, "**75.4 N**"),
        torque_max_N_m=([5.15, 5.15, 0.44], "+ roll/pitch torque at hover | **5.15 N m**"),
        arm_length_m=(0.35, "r = diagonal_size = **0.35 m**"),
        drag_attitude_K_N_m_s=([0.00134, 0.00134, 0.00267], "K_a = [0.00134, 0.00134, 0.00267]"),
        rotor_inertia_kg_m2=(0.0, "OURS: J_r = 0"), motor_time_constant_s=(0.0, "no first-order motor lag")),
}


def _load(name: str, overrides=()):
    return load_config(ROOT / "configs" / "airframes" / FRAMES[name], overrides)


# ------------------------------------------------------------------------------------------------------ the files

@pytest.mark.parametrize("name", FRAMES)
def test_every_airframe_file_loads_with_its_documented_values(name):
    cfg = _load(name)
    assert cfg.airframe.name == name
    assert 'extends = "../paper.toml"' in (ROOT / "configs" / "airframes" / FRAMES[name]).read_text().splitlines()
    for key, (value, doc_text) in DOCUMENTED[name].items():
        np.testing.assert_allclose(getattr(cfg.model, key), value, rtol=1e-12, err_msg=f"{name} [model] {key}")
        assert doc_text in DOC, f"{name} {key}: docs/airframes.md no longer says {doc_text!r}"
    assert cfg.plant == cfg.model  # no mismatch by default: the vehicle is what the controller believes
    # the envelope's cap of (19): one full authority of each channel, this frame's limits
    np.testing.assert_allclose(cfg.envelope.excess_cap, [cfg.model.thrust_max_N, *cfg.model.torque_max_N_m])
    # on the ground at the origin, level, facing yaw 0; figure8 by default; the paper's (65), unscaled
    sc = cfg.scenario
    assert list(sc.initial_position_m) == [0, 0, 0] and list(sc.initial_euler_rad) == [0, 0, 0]
    assert sc.desired_yaw_rad == 0.0 and sc.mission == "figure8"
    assert cfg.disturbance.kind == "paper" and cfg.disturbance.scale == 1.0
    assert list(cfg.disturbance.channel_scale) == [1.0] * 6


def test_the_torque_limits_are_the_docs_at_hover_authority():
    """docs/airframes.md section 5: at-hover angular authority (rad/s^2) roll/pitch and yaw, tau / J."""
    for name, (roll, yaw) in {"x500": (102, 5.1), "sih": (78, 6.5), "ardupilot-quad": (224, 9.6)}.items():
        m = _load(name).model
        alpha = m.torque_max_N_m / m.inertia_kg_m2
        assert abs(alpha[0] - roll) / roll < 0.01 and abs(alpha[2] - yaw) / yaw < 0.02, (name, alpha)


@pytest.mark.parametrize("name", FRAMES)
def test_the_builtin_missions_pass_each_files_limits(name):
    cfg = _load(name)
    for mission in ("hover", "figure8", "square"):
        assert mission in BUILTIN_NAMES
        start_mission(load_mission(mission), cfg, 0.0, np.zeros(3), np.zeros(3), 0.0)  # raises if refused


# --------------------------------------------------------------------------------------------- the knobs they use

def test_channel_scale_multiplies_each_channel_and_all_ones_is_bit_for_bit(cfg):
    assert isinstance(disturbance_from_config(cfg), PaperDisturbance)  # all ones: no wrapper
    k = [0.5, 1.0, 2.0, 0.0, 3.0, 0.1]
    scaled = disturbance_from_config(replace(cfg, disturbance__channel_scale=k, disturbance__scale=2.0))
    assert isinstance(scaled, ChannelScaled)
    for t in (1.0, 29.999, 30.0, 47.3):
        np.testing.assert_allclose(scaled(t), 2.0 * disturbance(t, 30.0) * np.array(k), rtol=0, atol=1e-15)


def test_motor_lag_is_a_first_order_step_response_and_zero_is_the_papers_plant(cfg):
    # the lag on the four channels (no rotors; with rotors it acts per rotor: tests/test_stock_dynamics.py)
    m = _load("x500", ["model.rotor_layout=none"]).model
    x0 = np.zeros(12)
    lagged = QuadrotorPlant(PlantParams.from_model(m), x0, 0.001)
    tau = m.motor_time_constant_s
    lagged.step(0.0, np.zeros(3))  # the lag starts at its first input
    torque = np.array([1.0, -1.0, 0.1])
    for _ in range(int(round(tau / 0.001))):
        lagged.step(0.0, torque)
    # after one time constant, 1 - 1/e of the step (exact discretisation)
    np.testing.assert_allclose(lagged.last_torque_N_m, torque * (1 - math.exp(-1.0)), rtol=1e-9)
    np.testing.assert_allclose(lagged.last_thrust_N, 0.0)
    # 0 = none: the applied input is the saturated demand, at once
    plain = QuadrotorPlant(PlantParams.from_model(cfg.model), x0, 0.001)
    plain.step(25.0, np.array([1.0, 2.0, 3.0]))
    assert plain.last_thrust_N == 25.0 and list(plain.last_torque_N_m) == [1.0, 2.0, 3.0]
    # the lag acts after the saturation (4): it never exceeds the limits
    for _ in range(200):
        lagged.step(1e6, np.array([1e6, -1e6, 1e6]))
    assert lagged.last_thrust_N <= m.thrust_max_N and np.all(np.abs(lagged.last_torque_N_m) <= m.torque_max_N_m)


def test_simbridge_fits_its_inner_loop_defaults_to_a_lagging_frame(cfg):
    from simbridge.autopilot import make_autopilot
    from simbridge.options import BridgeOptions
    from simbridge.vehicle import SimVehicle

    def params(c, **opts):
        ap = make_autopilot(SimVehicle(c), BridgeOptions(**opts), log=lambda text: None)
        return {k: v[0] for k, v in ap.params.items()}, ap.att.gains

    paper, gains = params(cfg)  # no lag: the defaults, unchanged
    assert (paper["MC_ROLL_P"], paper["MC_YAW_P"], paper["SIM_RATE_BW_RP"], paper["SIM_RATE_BW_Y"]) == \
        (60.0, 15.0, 200.0, 80.0)
    # the stiff profile on a lagging frame (the airframe files fly the stock profile, tests/test_stock_dynamics.py)
    stiff = ["simbridge.inner_loop=stiff"]
    x500, gains = params(_load("x500", stiff))  # 25 ms: rate bandwidth <= 1/tau = 40 rad/s, attitude P <= 40/4
    assert (x500["MC_ROLL_P"], x500["MC_YAW_P"], x500["SIM_RATE_BW_RP"], x500["SIM_RATE_BW_Y"]) == \
        (10.0, 10.0, 40.0, 40.0)
    assert gains.attitude_p == (10.0, 10.0, 10.0) and gains.rate_bandwidth == (40.0, 40.0, 40.0)
    ap_x500, _ = params(_load("x500", stiff), personality="ardupilot")
    assert ap_x500["ATC_ANG_RLL_P"] == 10.0 and ap_x500["SIM_RATE_BW_RP"] == 40.0
    explicit, gains = params(_load("x500", stiff), params={"MC_ROLL_P": 30.0})  # an explicit --param still wins
    assert explicit["MC_ROLL_P"] == 30.0 and gains.attitude_p[0] == 30.0


# ------------------------------------------------------------------------------------------------------- flights

@pytest.mark.slow
@pytest.mark.parametrize("name", FRAMES)
def test_figure8_and_hover_are_tracked_on_the_realistic_estimate(name):
    """The files as shipped ([noise] profile = "realistic": a late, drifting, noisy estimate at 200 Hz with jitter),
    judged on the true flight: tracked, no envelope violation, well inside the 1 m loss bound. Seed 7 (the seed of
    issue 19's measurement); docs/results/estimate.md's table has 20 seeds per cell."""
    from offboard.runlog import summarize
    from offboard.sim import run_simulation

    cfg = _load(name, ["noise.seed=7"])
    assert cfg.noise.profile == "realistic" and cfg.noise.state_rate_hz == 200.0
    for mission in ("figure8", "hover"):
        s = summarize(run_simulation(cfg, "ssnn-appc", progress=False, mission=load_mission(mission)))
        assert s["outcome"] == "tracked" and s["envelope_violations"] == 0 and not s["nonfinite"], (name, mission, s)
        assert s["max_position_error_m"] < 0.35, (name, mission, s["max_position_error_m"])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper", *FRAMES])
def test_hover_figure8_square_are_tracked_offline(name):
    """What `python -m offboard simulate --config <file> --mission M --set noise.profile=none` reports (docs/results/
    airframes.md, the table: each frame's tuning on the noiseless 1 kHz truth)."""
    from offboard.runlog import summarize
    from offboard.sim import run_simulation

    cfg = load_config(ROOT / "configs" / "paper.toml") if name == "paper" else _load(name, ["noise.profile=none"])
    for mission in ("hover", "figure8", "square"):
        s = summarize(run_simulation(cfg, "ssnn-appc", progress=False, mission=load_mission(mission)))
        assert s["tracked"] is True and s["envelope_violations"] == 0 and not s["nonfinite"], (name, mission, s)
        assert s["max_position_error_m"] < 0.3 and s["saturation_fraction"] < 0.01, (name, mission)


@pytest.mark.slow
def test_x500_flies_figure8_over_mavlink_from_the_ground_to_land_and_disarm(tmp_path):
    """`python -m offboard --sim --lockstep --config configs/airframes/x500.toml --output torque --mission figure8`:
    simbridge is the x500 (the same file); the vehicle takes off from the ground at the origin, flies, and the
    autopilot's LAND brings it down to a disarm."""
    args = ["--sim", "--lockstep", "--udp", free_port(), "--config", ROOT / "configs" / "airframes" / "x500.toml",
            "--output", "torque", "--mission", "figure8", "--out", tmp_path / "run", "--no-zenoh"]
    with Proc("offboard", args, tmp_path, "service", timeout_s=400) as svc:
        code = svc.wait()
    err = svc.stderr
    assert code == 0, err[-3000:]
    assert "mission figure8 reached land" in err and "requested LAND" in err, err[-2000:]
    assert "landed and disarmed" in err, err[-2000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["airframe"] == "x500" and s["mission"] == "figure8"
    assert s["tracked"] is True and s["ran_to_end"] and not s["nonfinite"] and s["envelope_violations"] == 0
    assert 50.0 < s["sim_s"] < 60.0, "flown to the land marker (53.7 s)"
    assert s["rms_position_m"]["10-30"] < 0.05 and s["rms_position_m"]["40-60"] < 0.05
    from offboard.report import load_run

    cols, _ = load_run(tmp_path / "run")
    # from the ground at the origin: the first estimate is the truth plus the realistic profile's error (2 cm drift)
    assert abs(cols["pos_x"][0]) < 0.1 and abs(cols["pos_y"][0]) < 0.1 and abs(cols["pos_z"][0]) < 0.1
