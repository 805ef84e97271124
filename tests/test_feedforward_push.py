"""Issue 20: the attitude output's body-rate feed-forward as each personality reads it, simbridge's --push, and
the feed-forward on the wire (type_mask 0)."""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from offboard.config import SetpointConfig, load_config
from offboard.control.types import ControlOutput, VehicleState
from offboard.mavlink.protocol import ATTITUDE_AND_RATES, M
from offboard.model.scenario import Push
from offboard.service.setpoints import OutputMode, SetpointEncoder
from simbridge.__main__ import _push
from simbridge.autopilot import make_autopilot
from simbridge.autopilot.setpoints import KIND_ATTITUDE
from simbridge.options import BridgeOptions
from simbridge.vehicle import SimVehicle

AIRFRAMES = Path(__file__).resolve().parents[1] / "configs" / "airframes"


def _parsed(personality: str, type_mask: int, rates) -> object:
    """The Setpoint a personality makes of one SET_ATTITUDE_TARGET (attitude + rates + thrust)."""
    cfg = load_config(AIRFRAMES / "x500_autopilot.toml")
    ap = make_autopilot(SimVehicle(cfg, disturbance=False), BridgeOptions(personality=personality),
                        log=lambda text: None)
    enc, parser = M.MAVLink(None, 255, 190), M.MAVLink(None, 1, 1)
    (msg,) = parser.parse_buffer(enc.set_attitude_target_encode(0, 1, 1, type_mask, [1, 0, 0, 0], *rates, 0.5)
                                 .pack(enc))
    return ap.parse_attitude_target(msg)


def test_px4_flies_only_the_yaw_feed_forward_and_ardupilot_all_three():
    px4 = _parsed("px4", 0, (0.3, -0.2, 0.1))
    assert px4.kind is KIND_ATTITUDE and tuple(px4.rates_frd) == (0.0, 0.0, pytest.approx(0.1))
    ap = _parsed("ardupilot", 0, (0.3, -0.2, 0.1))
    assert ap.kind is KIND_ATTITUDE and np.allclose(ap.rates_frd, (0.3, -0.2, 0.1))
    for personality in ("px4", "ardupilot"):  # type_mask 7: no feed-forward
        assert tuple(_parsed(personality, 7, (0.3, -0.2, 0.1)).rates_frd) == (0.0, 0.0, 0.0)
    assert tuple(_parsed("ardupilot", 0, (math.nan, 0.0, 0.0)).rates_frd) == (0.0, 0.0, 0.0)


def test_the_ardupilot_loop_leads_with_the_feed_forward():
    """The same attitude setpoint with a roll-rate feed-forward: the rate setpoint is higher by about it."""
    cfg = load_config(AIRFRAMES / "x500_autopilot.toml")
    q = (1.0, 0.0, 0.0, 0.0)
    out = []
    for ff in ((0.0, 0.0, 0.0), (0.5, 0.0, 0.0)):
        ap = make_autopilot(SimVehicle(cfg, disturbance=False), BridgeOptions(personality="ardupilot"),
                            log=lambda text: None)
        for _ in range(200):  # the shaper's rate ramps to its desired value at the acceleration limit
            r = ap.att.attitude_to_rates(q, q, ff)
        out.append(np.asarray(r))
    assert out[0][0] == pytest.approx(0.0, abs=1e-9)
    assert out[1][0] > 0.3


def test_the_encoder_sends_the_feed_forward_with_type_mask_0():
    model = load_config(AIRFRAMES / "x500.toml").model
    enc = SetpointEncoder(OutputMode.ATTITUDE, model, SetpointConfig(feedforward=True))
    out, state = ControlOutput(), VehicleState()
    out.thrust_N, out.desired_euler_rad = 20.0, np.array([0.1, 0.0, 0.0])
    out.desired_euler_rate_rad_s = np.array([0.4, 0.0, 0.0])
    sp = enc.encode(1, out, state)
    assert sp.rates_frd_rad_s is not None and sp.rates_frd_rad_s[0] == pytest.approx(0.4)
    assert int(ATTITUDE_AND_RATES) == 0
    plain = SetpointEncoder(OutputMode.ATTITUDE, model).encode(1, out, state)
    assert plain.rates_frd_rad_s is None and plain.q_wxyz == sp.q_wxyz
    lead = SetpointEncoder(OutputMode.ATTITUDE, model, SetpointConfig(attitude_lead_s=0.25)).encode(1, out, state)
    assert lead.q_wxyz != sp.q_wxyz  # phi 0.1 + 0.25 * 0.4 = 0.2
    w, x = lead.q_wxyz[0], lead.q_wxyz[1]
    assert 2.0 * math.atan2(x, w) == pytest.approx(0.2, abs=1e-9)


def test_push_is_a_force_on_the_window_and_parses():
    p = Push(None, (5.0, 0.0, -2.0), 20.0, 2.0, 2.5)
    assert np.all(p(19.999) == 0.0) and np.all(p(22.0) == 0.0)
    assert np.allclose(p(21.0), [2.0, 0.0, -0.8, 0.0, 0.0, 0.0])
    assert _push("5,0,0@20+2") == ((5.0, 0.0, 0.0), 20.0, 2.0)
    for bad in ("5,0@20+2", "5,0,0@20", "5,0,0+2", "nan,0,0@1+1", "5,0,0@-1+2", "5,0,0@1+0", "1e9,0,0@1+1"):
        with pytest.raises(argparse.ArgumentTypeError):
            _push(bad)
    with pytest.raises(ValueError):
        Push(None, (5.0, 0.0, 0.0), 1.0, 1.0, 0.0)


def test_simbridge_vehicle_feels_the_push_on_the_scenario_clock():
    cfg = load_config(AIRFRAMES / "x500.toml")
    cfg = dataclasses.replace(cfg, disturbance=dataclasses.replace(cfg.disturbance, kind="none"))
    v = SimVehicle(cfg, push=((5.0, 0.0, 0.0), 1.0, 2.0))
    assert np.all(v.disturbance(1.5) == 0.0)  # the clock has not started: nothing yet
    v.disturbance.start(10.0)
    assert v.disturbance(11.5)[0] == pytest.approx(5.0 / cfg.plant.mass_kg)
    assert v.disturbance(13.5)[0] == 0.0
