"""Issue 20: no setpoint beyond PX4's position-controller limits, ever (``offboard.control.limits``, the encoder,
the cascade), by property: many random draws with fixed seeds (no hypothesis), NaN, inf and huge values included."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from offboard.config import SetpointConfig, load_config
from offboard.control.limits import (SetpointLimits, euler_to_force_direction, force_to_euler, limit_body_rates,
                                     limit_force, limits_from_config, tilt_of_euler)
from offboard.control.types import ControlOutput, VehicleState
from offboard.service.setpoints import OutputMode, SetpointEncoder

STOCK = SetpointConfig(limits=True)
TOL = 1e-9
SPECIALS = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1e300, 1e-300, 0.0, -0.0, 5e-324)


def _draw_values(rng: np.random.Generator, n: int, scale: float) -> np.ndarray:
    """n floats: mostly normal around scale, a tenth log-uniform over 1e-300..1e300, a tenth special values."""
    v = rng.normal(0.0, scale, n)
    k = rng.random(n)
    v = np.where(k < 0.1, rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-300, 300, n), v)
    return np.where(k > 0.9, rng.choice(SPECIALS, n), v)


def _draw_limits(rng: np.random.Generator) -> SetpointLimits:
    """Limits anywhere within the schema's _ranges (thrust_min < thrust_max)."""
    r = SetpointConfig._ranges
    vals = {k: rng.uniform(lo, hi) for k, (lo, hi) in r.items()}
    if vals["thrust_min"] >= vals["thrust_max"]:
        vals["thrust_min"], vals["thrust_max"] = 0.05, 0.9
    cfg = dataclasses.replace(STOCK, **{k: float(v) for k, v in vals.items()})
    return limits_from_config(cfg, float(rng.uniform(1.0, 100.0)))


def _assert_within(f, lim: SetpointLimits, where: str) -> None:
    fx, fy, fz = f
    assert all(math.isfinite(v) for v in f), where
    n = math.sqrt(fx * fx + fy * fy + fz * fz) / lim.thrust_max_N
    assert lim.thrust_min - TOL <= n <= lim.thrust_max + TOL, (where, n)
    tilt = math.atan2(math.hypot(fx, fy), fz)
    assert tilt <= lim.tilt_max_rad + 1e-7, (where, math.degrees(tilt))


def test_limit_force_never_beyond_the_limits_for_any_input():
    rng = np.random.default_rng(20)
    for case in range(400):
        lim = _draw_limits(rng) if case % 2 else limits_from_config(STOCK, 34.2)
        f = _draw_values(rng, 3 * 50, lim.thrust_max_N).reshape(50, 3)
        fallback = float(_draw_values(rng, 1, lim.thrust_max_N)[0])
        for fx, fy, fz in f:
            _assert_within(limit_force(float(fx), float(fy), float(fz), fallback, lim), lim,
                           f"case {case}: {fx!r}, {fy!r}, {fz!r}")


def test_limit_force_leaves_a_setpoint_within_the_limits_alone_and_keeps_the_vertical_when_it_tilts():
    lim = limits_from_config(STOCK, 34.2)
    rng = np.random.default_rng(21)
    for _ in range(2000):  # inside: tilt < 40 deg, 0.2 < |T| < 0.9 (the priority step does not bite)
        tilt, az, n = rng.uniform(0, math.radians(40)), rng.uniform(-math.pi, math.pi), rng.uniform(0.2, 0.9)
        t = np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)]) * n * 34.2
        if math.hypot(t[0], t[1]) / 34.2 > 0.3 and n > math.sqrt(1 - 0.09):
            continue
        np.testing.assert_allclose(limit_force(*t, 0.0, lim), t, rtol=1e-12, atol=1e-12)
    # 60 deg asked at half thrust's vertical: 45 deg, the vertical kept, the horizontal gives way (PX4's order)
    fz = 0.4 * 34.2
    fx, fy, fz2 = limit_force(fz * math.tan(math.radians(60)), 0.0, fz, 0.0, lim)
    assert fz2 == pytest.approx(fz, rel=1e-12) and fy == 0.0
    assert math.degrees(math.atan2(fx, fz2)) == pytest.approx(45.0, abs=1e-9)
    # beyond MPC_THR_MAX, straight up: the vertical at MPC_THR_MAX; tilted: the horizontal keeps its margin
    assert limit_force(0.0, 0.0, 5 * 34.2, 0.0, lim) == pytest.approx((0.0, 0.0, 34.2))
    fx, fy, fz = limit_force(0.5 * 34.2, 0.0, 2.0 * 34.2, 0.0, lim)
    assert fx / 34.2 == pytest.approx(0.3) and fz / 34.2 == pytest.approx(math.sqrt(1 - 0.09))
    # nothing finite: the fallback, within the thrust range
    assert limit_force(math.nan, 0.0, 1.0, 17.0, lim) == (0.0, 0.0, 17.0)
    assert limit_force(0.0, math.inf, 1.0, 1e9, lim) == (0.0, 0.0, 34.2)


def test_limit_body_rates_and_the_attitude_helpers():
    lim = limits_from_config(STOCK, 10.0)
    rng = np.random.default_rng(22)
    r = _draw_values(rng, 3 * 3000, 5.0).reshape(3000, 3)
    for p, q, y in r:
        out = limit_body_rates(float(p), float(q), float(y), lim)
        assert all(math.isfinite(v) for v in out)
        assert abs(out[0]) <= lim.roll_rate_max_rad_s and abs(out[1]) <= lim.pitch_rate_max_rad_s
        assert abs(out[2]) <= lim.yaw_rate_max_rad_s
    for _ in range(500):  # force_to_euler inverts euler_to_force_direction (the two readings of (38))
        phi, theta, psi = rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-3, 3)
        d = euler_to_force_direction(phi, theta, psi)
        assert force_to_euler(*d, psi) == pytest.approx((phi, theta), abs=1e-9)
        assert tilt_of_euler(phi, theta) == pytest.approx(math.atan2(math.hypot(d[0], d[1]), d[2]), abs=1e-9)


def _tilt_of_q(q) -> float:
    w, x, y, z = q
    return math.acos(min(max(1.0 - 2.0 * (x * x + y * y), -1.0), 1.0))


def _encoder(mode, setpoint):
    return SetpointEncoder(mode, load_config("configs/airframes/x500.toml").model, setpoint)


@pytest.mark.parametrize("mode", [OutputMode.ATTITUDE, OutputMode.RATES])
@pytest.mark.parametrize("feedforward", [False, True])
@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # (NaN and inf among the draws)
def test_every_encoded_setpoint_is_within_the_limits(mode, feedforward):
    sp_cfg = dataclasses.replace(STOCK, feedforward=feedforward, attitude_lead_s=0.3 if feedforward else 0.0)
    enc = _encoder(mode, sp_cfg)
    lim = enc.limits
    rng = np.random.default_rng(23 + feedforward)
    state, out = VehicleState(), ControlOutput()
    n = 4000
    vals = {k: _draw_values(rng, 3 * n, s).reshape(n, 3) for k, s in
            (("euler", 1.5), ("rate", 8.0), ("ff", 8.0), ("att", 0.3))}
    thrust = _draw_values(rng, n, 20.0)
    clamped = 0
    for i in range(n):
        out.thrust_N = float(thrust[i])
        out.desired_euler_rad = vals["euler"][i].copy()
        out.euler_rate_command_rad_s = vals["rate"][i].copy()
        out.desired_euler_rate_rad_s = vals["ff"][i].copy()
        state.euler_rad = vals["att"][i].copy()
        sp = enc.encode(i, out, state)
        assert math.isfinite(sp.thrust01)
        values = (sp.q_wxyz or ()) + (sp.rates_frd_rad_s or ())
        assert all(math.isfinite(v) for v in values), (i, sp)
        if mode is OutputMode.ATTITUDE:
            assert _tilt_of_q(sp.q_wxyz) <= lim.tilt_max_rad + 1e-7, (i, sp)
            if not feedforward:
                assert sp.rates_frd_rad_s is None  # type_mask 7: no rates on the wire
        if sp.thrust01 != 0.0 or mode is OutputMode.RATES:  # (0 only from the neutral-on-the-ground path)
            assert lim.thrust_min - TOL <= sp.thrust01 <= lim.thrust_max + TOL, (i, sp)
        if sp.rates_frd_rad_s is not None:
            p, q, r = sp.rates_frd_rad_s
            assert abs(p) <= lim.roll_rate_max_rad_s and abs(q) <= lim.pitch_rate_max_rad_s
            assert abs(r) <= lim.yaw_rate_max_rad_s
            clamped += abs(p) == lim.roll_rate_max_rad_s or abs(r) == lim.yaw_rate_max_rad_s
    # the draws did reach beyond the limits: tilts limited (attitude), rates at their clamp (rates)
    if mode is OutputMode.ATTITUDE:
        assert enc.limited_count > n // 10
    else:
        assert clamped > n // 10


def test_without_the_limits_the_encoder_sends_what_it_is_given():
    """The property above is the limits' doing: without them a 70 deg attitude goes out as 70 deg."""
    enc = _encoder(OutputMode.ATTITUDE, SetpointConfig())
    out, state = ControlOutput(), VehicleState()
    out.thrust_N, out.desired_euler_rad = 20.0, np.array([0.0, math.radians(70.0), 0.0])
    sp = enc.encode(1, out, state)
    assert math.degrees(_tilt_of_q(sp.q_wxyz)) == pytest.approx(70.0)
    assert sp.rates_frd_rad_s is None
    lim_enc = _encoder(OutputMode.ATTITUDE, STOCK)
    lim_sp = lim_enc.encode(1, out, state)
    assert math.degrees(_tilt_of_q(lim_sp.q_wxyz)) == pytest.approx(45.0)
    # the vertical thrust kept: 20 cos 70 deg
    vertical_N = lim_sp.thrust01 * lim_enc.thrust_max_N * math.cos(math.radians(45.0))
    assert vertical_N == pytest.approx(20.0 * math.cos(math.radians(70)))


def test_the_cascade_with_limits_never_asks_beyond_them():
    """ssnn-appc with [setpoint] limits on x500.toml, fed random states far from the reference: Theta_d and the
    thrust (what simulate flies, and what the attitude output sends) stay within the limits."""
    from offboard.control.cascade import SSNNAPPC
    from offboard.control.types import Reference
    cfg = load_config("configs/airframes/x500.toml")
    cfg = dataclasses.replace(cfg, setpoint=STOCK)
    ctrl = SSNNAPPC(cfg)
    lim = limits_from_config(STOCK, cfg.model.thrust_max_N)
    rng = np.random.default_rng(24)
    state, ref = VehicleState(), Reference()
    beyond = 0
    for k in range(3000):
        state.position_m = rng.normal(0.0, 5.0, 3) * (10.0 if k % 10 == 0 else 1.0)
        state.velocity_m_s = rng.normal(0.0, 3.0, 3)
        state.euler_rad = rng.normal(0.0, 0.3, 3)
        state.euler_rate_rad_s = rng.normal(0.0, 1.0, 3)
        out = ctrl.update(k * 0.001, state, ref)
        phi, theta = out.desired_euler_rad[0], out.desired_euler_rad[1]
        assert math.isfinite(phi) and math.isfinite(theta) and math.isfinite(out.thrust_N)
        assert tilt_of_euler(phi, theta) <= lim.tilt_max_rad + 1e-7, k
        assert lim.thrust_min * lim.thrust_max_N * (1 - 1e-12) <= out.thrust_N <= lim.thrust_max * lim.thrust_max_N
        beyond += out.thrust_demand_N > lim.thrust_max_N or tilt_of_euler(phi, theta) > lim.tilt_max_rad - 1e-6
    assert beyond > 100  # the draws did drive it to the limits
