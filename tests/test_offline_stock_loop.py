"""The offline loop flies the stock autopilot loops (issues 19 and 20): ``[scenario] output = "attitude" | "rates"``
sends the service's setpoints (offboard/setpoints.py) through the inner loop simbridge runs
(offboard/model/stock_loops.py), so a sweep can map flights "through the stock loops" without MAVLink."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from offboard.config import ConfigError, load_config
from offboard.model.stock_loops import PX4StockLoop, px4_stock_loop, stock_defaults, stock_loop
from offboard.runlog import summarize
from offboard.sim import autopilot_inner_loop, run_simulation
from service_procs import Proc, free_port

ROOT = Path(__file__).resolve().parents[1]
X500_AP = ROOT / "configs" / "airframes" / "x500_autopilot.toml"
# OURS: figure8 for 15 s, noise off: past the take-off transient and into the 10-30 s RMS window (the figures are
# the summary's), short enough for a lockstep flight in under a minute
DURATION_S = 15.0
# OURS: measured at 20 s (x500_autopilot.toml before its disturbance observer, [controller]; with it the two agree
# within the same tolerance), offline 0.087128 m against lockstep 0.087120 m RMS (10-30 s) on PX4 / x500, 0.096156
# against 0.096165 m on ArduCopter / its SITL quad, per axis within 1e-5 m:
# the same loops on the same plant; what differs is the lockstep's take-off on the ground contact and its start
# phase of the attitude-loop divider. 0.05 mm is 5 times that. What it tells apart (PX4, 15 s, offline): the torque
# output differs by 2.2 / 1.9 / 0.1 mm per axis, a rate loop at x0.5 by 19 mm in x, one at x2 by 0.11 mm in x.
TOLERANCE_M = 0.00005


def test_the_default_output_is_torque_and_has_no_autopilot():
    cfg = load_config(X500_AP)
    assert cfg.scenario.output == "torque"
    assert autopilot_inner_loop(cfg, 0.001) == (None, None)
    with pytest.raises(ConfigError):
        load_config(X500_AP, overrides=["scenario.output=thrust"])


def test_the_offline_autopilot_is_the_personalitys_stock_loop_with_the_rate_gain_scale():
    cfg = load_config(X500_AP, overrides=["scenario.output=attitude", "simbridge.rate_gain_scale=0.3"])
    encoder, ap = autopilot_inner_loop(cfg, 0.001)
    assert isinstance(ap.loop, PX4StockLoop) and encoder.limited  # x500_autopilot.toml's [setpoint] limits
    stock = stock_loop("px4", stock_defaults("px4"), ap.loop.J, ap.loop.authority, 0.001)
    np.testing.assert_allclose(ap.loop._kp, 0.3 * stock._kp)  # PX4 MC_*RATE_K scales P, I and D
    np.testing.assert_allclose(ap.loop._ki, 0.3 * stock._ki)
    np.testing.assert_allclose(ap.loop._kd, 0.3 * stock._kd)
    same = px4_stock_loop(stock_defaults("px4"), stock.gains, stock.J, stock.authority, 0.001, 1.0)
    assert same._kp.tobytes() == stock._kp.tobytes()  # x1 is the parameters bit for bit


@pytest.mark.parametrize("frame, personality", [("x500_autopilot.toml", "px4"),
                                                ("ardupilot_quad_autopilot.toml", "ardupilot")])
def test_an_offline_flight_through_the_stock_loop_matches_lockstep_over_mavlink(tmp_path, frame, personality):
    sets, path = ["noise.profile=none"], ROOT / "configs" / "airframes" / frame
    cfg = load_config(path, overrides=sets + ["scenario.output=attitude", "scenario.mission=figure8",
                                              f"simbridge.personality={personality}"])
    off = run_simulation(cfg, "ssnn-appc", duration_s=DURATION_S, progress=False)
    assert off.completed
    off_s = summarize(off)
    args = ["--sim", "--lockstep", "--udp", free_port(), "--personality", personality, "--config", path,
            "--output", "attitude", "--mission", "figure8", "--duration", DURATION_S, "--set", sets[0],
            "--out", tmp_path / "run", "--no-zenoh", "--quiet"]
    with Proc("offboard", args, tmp_path, "service", timeout_s=500) as svc:
        code = svc.wait()
    assert code == 0, svc.stderr[-3000:]
    ls = json.loads((tmp_path / "run" / "summary.json").read_text())
    rms_off = off_s["rms_position_m"]["10-30"]
    assert ls["outcome"] == "tracked"
    assert abs(ls["rms_position_m"]["10-30"] - rms_off) < TOLERANCE_M, (ls["rms_position_m"], rms_off)
    for axis in "xyz":
        a_off = off_s["rms_per_axis"]["position"]["10-30"][axis]
        assert abs(ls["rms_per_axis"]["position"]["10-30"][axis] - a_off) < TOLERANCE_M, axis


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
def test_simbridge_flies_the_same_rate_gain_scale(personality):
    from simbridge.autopilot import make_autopilot
    from simbridge.options import BridgeOptions
    from simbridge.vehicle import SimVehicle

    def loop(*sets):
        cfg = load_config(X500_AP, overrides=list(sets))
        return make_autopilot(SimVehicle(cfg, disturbance=False), BridgeOptions(personality=personality),
                              log=lambda text: None).att

    stock, soft = loop(), loop("simbridge.rate_gain_scale=0.3")
    if personality == "px4":
        np.testing.assert_allclose(soft._kp, 0.3 * stock._kp)
        np.testing.assert_allclose(soft._kd, 0.3 * stock._kd)
    else:
        np.testing.assert_allclose(np.asarray(soft.rate.p), 0.3 * np.asarray(stock.rate.p))
        np.testing.assert_allclose(np.asarray(soft.rate.i), 0.3 * np.asarray(stock.rate.i))
    offline = autopilot_inner_loop(load_config(X500_AP, overrides=[
        "scenario.output=rates", f"simbridge.personality={personality}", "simbridge.rate_gain_scale=0.3"]), 0.001)[1]
    assert type(offline.loop) is type(soft)
    np.testing.assert_array_equal(offline.loop.authority, soft.authority)  # the same mixer normalisation
