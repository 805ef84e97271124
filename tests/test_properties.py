"""Property-based tests (issue 10, ``hypothesis``) of the three places where outside values enter: the state decoder
(what the vehicle says), the setpoint encoder (what the controller says, before the wire) and the config loader
(what the operator says). Derandomized and bounded (``max_examples``), so they are the same on every run and take a
few seconds in all."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import PAPER
from offboard.config import ConfigError, load_config
from offboard.control.types import ControlOutput, VehicleState
from offboard.mavlink.protocol import M
from offboard.service.decoder import StateDecoder
from offboard.service.setpoints import MAX_RATE_RAD_S, OutputMode, SetpointEncoder

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=32)
WILD = st.one_of(ANY_FLOAT, st.sampled_from([0.0, -0.0, 1e-45, 3.4e38, -3.4e38, math.pi, 7.0, 49.9, 50.1]))
TIME_MS = st.one_of(st.integers(0, 2**32 - 1), st.sampled_from([0, 1, 2, 0xFFFFFFF0, 2**32 - 1]))


class StepClock:
    """A wall clock that moves 1 ms per reading: the decoder's clock rule, without the real one."""

    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        self.now += 0.001
        return self.now


def _message(kind: str, t_ms: int, vals):
    if kind == "ATTITUDE":
        return M.MAVLink_attitude_message(t_ms, *vals)
    return M.MAVLink_local_position_ned_message(t_ms, *vals)


MESSAGES = st.lists(st.tuples(st.sampled_from(["ATTITUDE", "LOCAL_POSITION_NED"]), TIME_MS,
                              st.lists(WILD, min_size=6, max_size=6)), min_size=1, max_size=30)


@SETTINGS
@given(MESSAGES)
def test_the_decoder_takes_only_plausible_states_and_never_raises(msgs):
    dec = StateDecoder(max_step_ms=250.0, clock=StepClock())
    last = {"ATTITUDE": -1, "LOCAL_POSITION_NED": -1}
    out = VehicleState()
    for kind, t_ms, vals in msgs:
        before = (dec.att_ms, dec.pos_ms, dec.rpy_ned.copy(), dec.pos_ned.copy(), dec.messages)
        taken = dec.feed(_message(kind, t_ms, vals))
        if not taken:  # a refused message changes nothing
            assert (dec.att_ms, dec.pos_ms, dec.messages) == (before[0], before[1], before[4])
            assert np.array_equal(dec.rpy_ned, before[2]) and np.array_equal(dec.pos_ned, before[3])
            continue
        assert all(math.isfinite(v) for v in vals), "a non-finite value was taken"
        assert t_ms >= last[kind], "its clock went back"
        last[kind] = t_ms
        if dec.has_state:
            dec.take(out)
            assert all(np.all(np.isfinite(a)) for a in (out.position_m, out.velocity_m_s, out.euler_rad,
                                                         out.euler_rate_rad_s))
    assert dec.messages + dec.rejected == len(msgs)


OUTPUTS = st.tuples(WILD, st.lists(WILD, min_size=3, max_size=3), st.lists(WILD, min_size=3, max_size=3),
                    st.lists(WILD, min_size=3, max_size=3))
STATES = st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3)


@SETTINGS
@given(st.sampled_from(list(OutputMode)), OUTPUTS, STATES, TIME_MS)
def test_the_encoder_never_sends_a_non_finite_or_absurd_setpoint(cfg, mode, values, euler, t_ms):
    thrust, torque, att, rates = values
    out = ControlOutput()
    out.thrust_N = thrust
    out.torque_N_m[:], out.desired_euler_rad[:], out.euler_rate_command_rad_s[:] = torque, att, rates
    state = VehicleState()
    state.euler_rad[:] = euler
    sp = SetpointEncoder(mode, cfg.model).encode(t_ms, out, state)
    field = sp.q_wxyz or sp.rates_frd_rad_s or sp.torque_frd01
    assert sp.mode is mode and sp.time_boot_ms == t_ms and field is not None
    assert all(math.isfinite(v) for v in (sp.thrust01, *field)) and 0.0 <= sp.thrust01 <= 1.0
    if mode is OutputMode.TORQUE:
        assert all(-1.0 <= v <= 1.0 for v in sp.torque_frd01)
    elif mode is OutputMode.ATTITUDE:
        assert math.isclose(sum(v * v for v in sp.q_wxyz), 1.0, rel_tol=1e-9)
    else:
        assert all(abs(v) <= MAX_RATE_RAD_S for v in sp.rates_frd_rad_s)
    # and it packs as the message it goes out as
    enc = M.MAVLink(None, 255, 191)
    if mode is OutputMode.TORQUE:
        M.MAVLink_set_actuator_control_target_message(t_ms * 1000, 0, 1, 1, [*sp.torque_frd01, sp.thrust01] +
                                                      [0.0] * 4).pack(enc)
    else:
        M.MAVLink_set_attitude_target_message(t_ms, 1, 1, 7, list(sp.q_wxyz or (1, 0, 0, 0)), 0, 0, 0,
                                              sp.thrust01).pack(enc)


_KEYS = [("service", k) for k in ("heartbeat_timeout_s", "state_timeout_s", "state_rate_hz", "tlog_max_mb",
                                  "latency_compensation", "latency_max_ms", "latency_window_s",
                                  "latency_residual_s", "timesync_rate_hz", "mode_retries", "zenoh_prefix")]
_KEYS += [("model", "mass_kg"), ("model", "inertia_kg_m2"), ("model", "thrust_max_N"), ("plant", "mass_kg"),
          ("controller", "kp1"), ("controller", "q1"), ("scenario", "dt_s"), ("scenario", "initial_position_m"),
          ("disturbance", "kind"), ("disturbance", "scale"), ("supervisor", "enabled"), ("limits", "max_tilt_rad"),
          ("envelope", "k1"), ("nonsense", "key"), ("service", "no_such_key")]
VALUES = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "-1", "0", "1e300", "true", "[]", "[1, 2]", "[nan, 1, 2]", '"x"',
                     "predict", "off", "gust", "{}", "=", "", "[[1]]", "1e-300", "2.5", "[1, 2, 3]"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**20, 10**20).map(str),
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=12))


@settings(max_examples=120, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.sampled_from(_KEYS), VALUES), min_size=1, max_size=3))
def test_the_config_loader_says_what_is_wrong_or_gives_a_sane_config(overrides):
    texts = [f"{s}.{k}={v}" for (s, k), v in overrides]
    try:
        cfg = load_config(PAPER, texts)
    except ConfigError as exc:
        assert str(exc), "an error names what is wrong"
        return
    sv, m = cfg.service, cfg.model
    assert sv.latency_compensation in ("predict", "off") and sv.latency_max_ms > 0 and sv.timesync_rate_hz >= 0
    for v in (sv.heartbeat_timeout_s, sv.state_timeout_s, sv.latency_max_ms, sv.latency_window_s, m.mass_kg,
              m.thrust_max_N, cfg.scenario.dt_s):
        assert math.isfinite(v) and v > 0, "a loaded config holds no NaN, infinite or non-positive value"
    assert np.all(np.isfinite(m.inertia_kg_m2)) and np.all(np.asarray(m.inertia_kg_m2) > 0)
    assert np.all(np.isfinite(cfg.scenario.initial_position_m))


@pytest.fixture(scope="module")
def cfg():
    return load_config(PAPER)
