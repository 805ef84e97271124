"""The supervisor (issue 9, graceful degradation): the envelope's reopen hook, the per-step judgement (recovery
and hand-over), the [supervisor] section and the outcome of summary.json. The closed-loop stresses are in
test_stress.py."""

import dataclasses
import math

import numpy as np
import pytest

from conftest import PAPER
from offboard.config import ConfigError, SupervisorConfig, load_config
from offboard.control.envelope import Envelope, rho_of
from offboard.control.registry import make_controller
from offboard.control.types import Reference, VehicleState
from offboard.runlog import outcome_cell, run_outcome
from offboard.supervisor import HANDOVER_KINDS, Supervisor, make_supervisor


@pytest.fixture(scope="module")
def on():
    return load_config(PAPER, ["supervisor.enabled=true"])


# ------------------------------------------------------------------------------------------------- the hook


def test_reopen_restarts_the_decay_of_one_axis_only(cfg):
    env, ev = Envelope(cfg.envelope), cfg.envelope
    e = np.zeros(3)
    env.evaluate(20.0, e, 0)
    before = env.rho.copy()
    assert before[2] == pytest.approx((ev.rho0[2] - ev.rho_inf[2]) * math.exp(-ev.gamma_1_s[2] * 20) + ev.rho_inf[2])
    assert env.reopen(2, 20.0, 2.0) == 2.0
    assert env.recoveries.tolist() == [0, 0, 1, 0, 0, 0]
    env.evaluate(20.0, e, 0)
    assert env.rho[2] == pytest.approx(2.0) and env.rho[0] == before[0] and env.rho[1] == before[1]
    env.evaluate(25.0, e, 0)  # (18) again from 2.0 at t = 20, at the same gamma
    decayed = (2.0 - ev.rho_inf[2]) * math.exp(-ev.gamma_1_s[2] * 5.0) + ev.rho_inf[2]
    assert env.rho[2] == pytest.approx(decayed)
    assert env.reopen(2, 25.0, 0.01) == pytest.approx(decayed), "a reopen never narrows the envelope"
    env.evaluate(25.0, e, 0)
    assert env.rho[2] == pytest.approx(decayed) and env.recoveries[2] == 2
    env.reset()
    env.evaluate(20.0, e, 0)
    assert env.rho.tolist()[:3] == before.tolist()[:3] and env.recoveries.sum() == 0


def test_reopen_takes_the_saturation_widening_into_account(cfg):
    env, ev = Envelope(cfg.envelope), cfg.envelope
    env.delta_u[2] = 0.5  # the theta torque's auxiliary: widens axis 4 by k1 (exp(k2 0.5) - 1)
    widening = ev.k1[4] * (math.exp(ev.k2[4] * 0.5) - 1.0)
    assert env.reopen(4, 30.0, 3.0) == pytest.approx(3.0 - widening)
    env.evaluate(30.0, np.zeros(3), 3)
    assert env.rho[4] == pytest.approx(3.0), "the whole rho of (18) is what was asked"
    with pytest.raises(ValueError):
        env.reopen(4, 30.0, math.nan)


def test_without_a_reopen_the_envelope_is_18_exactly(cfg):
    env, ev = Envelope(cfg.envelope), cfg.envelope
    for t in (0.0, 3.3, 17.0, 59.999):
        env.evaluate(t, np.zeros(3), 3)
        for i in range(3, 6):
            assert env.rho[i] == rho_of(t, 0.0, ev.rho0[i], ev.rho_inf[i], ev.gamma_1_s[i], ev.k1[i], ev.k2[i])


# ------------------------------------------------------------------------------------------------ the config


def test_the_section_is_off_by_default_and_paper_toml_says_the_defaults(cfg):
    assert SupervisorConfig().enabled is False and cfg.supervisor.enabled is False
    assert cfg.supervisor == SupervisorConfig(), "a file without [supervisor] gets paper.toml's thresholds"
    assert make_supervisor(cfg, make_controller("ssnn-appc", cfg)) is None


@pytest.mark.parametrize("bad", ["supervisor.reopen_fraction=0.96", "supervisor.recover_ratio=1.0",
                                 "supervisor.saturation_s=0", "supervisor.max_tilt_rad=4", "supervisor.arm_after_s=-1",
                                 "supervisor.geofence_margin_m=-1", "supervisor.max_position_error_m=0"])
def test_bad_thresholds_are_refused(bad):
    with pytest.raises(ConfigError, match=r"\[supervisor\]"):
        load_config(PAPER, [bad])


# ------------------------------------------------------------------------------------------------- one step


def _hovering(cfg, name="ssnn-appc", t=20.0):
    """A controller stepped once on a vehicle hovering on its reference, and that state and reference."""
    ctrl = make_controller(name, cfg)
    st, ref = VehicleState(), Reference()
    st.position_m[:] = ref.position_m[:] = (1.0, 2.0, 5.0)
    out = ctrl.update(t, st, ref)
    return ctrl, st, ref, out


def test_a_quiet_step_is_left_alone(on):
    ctrl, st, ref, out = _hovering(on)
    sup = Supervisor(on, ctrl)
    assert sup.step(20.0, st, ref, out) is None and sup.report().recoveries == 0
    assert sup.report().handed_over_at_s is None and sup.report().handover_reason == ""


@pytest.mark.parametrize("kind", HANDOVER_KINDS)
def test_each_hard_limit_hands_over_once_and_for_good(on, kind):
    ctrl, st, ref, out = _hovering(on)
    sup = Supervisor(on, ctrl)
    if kind == "setpoint":
        out.torque_N_m[1] = math.inf
    elif kind == "tilt":
        st.euler_rad[:] = (1.3, 1.0, 0.0)  # acos(cos 1.3 cos 1.0) = 1.47 rad < 90 deg: flown on
        assert sup.step(19.999, st, ref, out) is None, "past 60 deg, inside 90 deg, a tracking flight is not handed over"
        st.euler_rad[:] = (1.7, 0.3, 0.0)  # acos(cos 1.7 cos 0.3) = 1.69 rad > 90 deg: on its side
    elif kind == "geofence":
        st.position_m[2] = ref.position_m[2] = -0.6  # below [limits] geofence_min_m z = -0.5 (origin 0)
    else:
        ref.position_m[0] += 1.5  # [supervisor] max_position_error_m (issue 21: 1.5 m, below the lost 2 m)
    h = sup.step(20.0, st, ref, out)
    assert h is not None and h.kind == kind and h.t_s == 20.0 and h.reason
    out.torque_N_m[1] = 0.0
    assert sup.step(20.001, st, ref, out) is h, "the first hand-over is final"
    r = sup.report()
    assert r.handed_over_at_s == 20.0 and r.handover_reason.startswith(kind + ":")


def test_the_position_error_limit_waits_for_the_start_up_and_the_geofence_moves_with_the_origin(on):
    ctrl, st, ref, out = _hovering(on)
    ref.position_m[0] += 2.9  # 2.9 m off: a start-up, not a loss, before arm_after_s (10 s; under its 3 m cap)
    sup = Supervisor(on, ctrl)
    assert sup.step(9.999, st, ref, out) is None
    assert sup.step(10.0, st, ref, out).kind == "position_error"
    ctrl, st, ref, out = _hovering(on)
    st.position_m[:] = ref.position_m[:] = (25.0, 0.0, 5.0)  # 25 m out: outside the fence about 0 ...
    assert Supervisor(on, ctrl).step(5.0, st, ref, out).kind == "geofence"
    assert Supervisor(on, ctrl, origin_m=(10.0, 0.0, 0.0)).step(5.0, st, ref, out) is None  # ... not about 10


def test_an_error_at_the_envelope_reopens_that_axis(on):
    ctrl, st, ref, out = _hovering(on)
    sup, ins = Supervisor(on, ctrl), out.internals
    ins.position_error_m[1] = 0.96 * ins.rho[1]
    ins.attitude_error_rad[2] = -0.9 * ins.rho[5]  # under the ratio: left alone
    assert sup.step(20.0, st, ref, out) is None
    assert sup.recoveries.tolist() == [0, 1, 0, 0, 0, 0] and ins.recoveries.tolist() == [0, 1, 0, 0, 0, 0]
    env = ctrl.envelope
    assert env.t_start[1] == 20.0 and env.rho_start[1] == pytest.approx(0.96 * ins.rho[1] / 0.25)
    ctrl.update(20.001, st, ref)  # the next step flies the re-opened envelope (|e| back at 0: rho itself)
    assert ins.rho[1] == pytest.approx(env.rho_start[1], rel=1e-3) and ins.rho[5] < 0.2


def test_a_long_saturation_reopens_the_axes_of_its_channel(on):
    ctrl, st, ref, out = _hovering(on)
    sup, ins = Supervisor(on, ctrl), out.internals
    ins.attitude_error_rad[:] = 0.3 * ins.rho[3:]  # above reopen_fraction (0.25) of rho, far below the ratio
    out.saturated[:] = (False, False, True, False)  # the theta torque: drives axis theta only
    for k in range(600):  # 0.6 s of unbroken saturation
        assert sup.step(20.0 + k * 0.001, st, ref, out) is None
    assert sup.recoveries.tolist() == [0, 0, 0, 0, 1, 0]
    assert ctrl.envelope.t_start[4] == pytest.approx(20.5)
    out.saturated[:] = (True, False, False, False)  # thrust, broken after 0.4 s: nothing
    for k in range(400):
        sup.step(21.0 + k * 0.001, st, ref, out)
    out.saturated[:] = False
    sup.step(21.4, st, ref, out)
    assert sup.recoveries.sum() == 1


def test_a_torque_the_service_does_not_send_triggers_nothing(on):
    """attitude / rates outputs send only the thrust: the controller's own torque saturation is not the vehicle's."""
    ctrl, st, ref, out = _hovering(on)
    sup, ins = Supervisor(on, ctrl, channels_sent=(True, False, False, False)), out.internals
    ins.attitude_error_rad[:] = 0.3 * ins.rho[3:]
    ins.position_error_m[:] = 0.3 * ins.rho[:3]
    out.saturated[:] = (False, True, True, True)
    for k in range(600):
        assert sup.step(20.0 + k * 0.001, st, ref, out) is None
    assert sup.recoveries.sum() == 0
    out.saturated[:] = (True, True, True, True)  # the thrust is sent: it still counts
    for k in range(600):
        sup.step(21.0 + k * 0.001, st, ref, out)
    assert sup.recoveries[:3].tolist() == [1, 1, 1] and sup.recoveries[3:].sum() == 0


@pytest.mark.parametrize("output", ["attitude", "rates"])
def test_offline_as_over_mavlink_the_unsent_torques_trigger_nothing(output):
    """``simulate`` / ``sweep`` build the supervisor from ``[scenario] output`` as the service builds it from
    ``--output``: offline through a stock loop in ``attitude`` the yaw torque the controller computes but never
    sends once re-opened psi (x500_autopilot.toml, realistic seed 5: "degraded" offline, the flight unchanged)."""
    cfg = load_config(PAPER, ["supervisor.enabled=true", f"scenario.output={output}"])
    ctrl, st, ref, out = _hovering(cfg)
    sup, ins = make_supervisor(cfg, ctrl), out.internals
    ins.attitude_error_rad[:] = 0.3 * ins.rho[3:]
    out.saturated[:] = (False, True, True, True)
    for k in range(600):
        assert sup.step(20.0 + k * 0.001, st, ref, out) is None
    assert sup.recoveries.sum() == 0
    assert make_supervisor(cfg, ctrl, output="torque")._sent.all()


def test_ftdo_has_no_envelope_to_reopen_but_is_handed_over(on):
    ctrl, st, ref, out = _hovering(on, "ft-do")
    sup = Supervisor(on, ctrl)
    assert sup.reopen is None
    out.internals.position_error_m[0] = 2.0 * out.internals.rho[0]
    assert sup.step(20.0, st, ref, out) is None and sup.recoveries.sum() == 0
    st.euler_rad[1] = 1.7
    assert sup.step(20.001, st, ref, out).kind == "tilt"


# ---------------------------------------------------------------------------------------------- the outcome


def test_the_outcome_words():
    assert run_outcome(True, 0, None) == "tracked"
    assert run_outcome(True, 3, None) == "degraded"  # issue 21: a re-opened envelope is not "tracked"
    assert run_outcome(False, 0, None) == "degraded"  # off the tolerance, not lost
    assert run_outcome(True, 0, None, safety_s=2.5) == "degraded"  # the safety controller flew part of it
    assert run_outcome(False, 3, None, lost_at_s=31.2) == "lost"
    assert run_outcome(True, 0, None, nonfinite=True) == "lost"
    assert run_outcome(False, 0, 36.9) == "handed_over" and run_outcome(None, 0, 1.6) == "handed_over"
    assert run_outcome(False, 0, 36.9, lost_at_s=35.0) == "lost", "a hand-over after the loss does not excuse it"
    assert run_outcome(None, 0, None) is None
    assert outcome_cell({"outcome": "handed_over", "handed_over_at_s": 36.93, "handover_reason": "tilt: 1.1 rad",
                         "tracked": False, "lost_at_s": 36.93, "ran_to_end": True}) == "handed over at 36.9 s (tilt)"
    assert outcome_cell({"outcome": "degraded", "recoveries": 6, "tracked": True, "ran_to_end": True}) == \
        "degraded (6 re-opens)"
    assert outcome_cell({"outcome": "degraded", "recoveries": 0, "safety_s": 3.25, "tracked": False}) == \
        "degraded (safety 3.2 s, off tolerance)"
    assert outcome_cell({"outcome": "lost", "tracked": False, "lost_at_s": 31.255}) == "lost at 31.3 s"


def test_the_report_is_frozen(on):
    ctrl, st, ref, out = _hovering(on)
    r = Supervisor(on, ctrl).report()
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.handed_over_at_s = 1.0


# ------------------------------------------------------------------------------------- the service's hook


class _Session:
    """What FlightLoop._step touches of a session: its state, encoder and send (nothing on the wire)."""

    def __init__(self, cfg, st):
        from offboard.service.latency import LatencyCompensator
        from offboard.service.setpoints import OutputMode

        self.cfg, self.state, self.period_s, self.lockstep, self.sent = cfg, st, 0.001, True, []
        self.fast_step = False  # one step per state (Session.use_fast_step)
        self.encoder, self.mode = self, OutputMode.TORQUE  # (the encoder's output mode: the follow guard reads it)
        self.latency = LatencyCompensator(cfg, OutputMode.TORQUE, lockstep=True)  # lockstep: nothing predicted

    def encode(self, ms, out, st):
        return ("setpoint", ms, out.thrust_N)

    def send(self, sp):
        self.sent.append(sp)


class _Source:
    def __init__(self, ref):
        self.ref = ref

    def sample(self, t, out):
        out.position_m[:] = self.ref.position_m
        return out


def test_the_flight_loop_withholds_the_setpoint_of_a_hand_over(on):
    from offboard.recorder import FlightRecorder
    from offboard.service.flight import FlightLoop, FlightOutputs

    ctrl, st, ref, _ = _hovering(on)
    ctrl.reset()
    session, rec = _Session(on, st), FlightRecorder(10, 10, ctrl.internals)
    loop = FlightLoop(session, ctrl, None, FlightOutputs(rec), 60.0, supervisor=Supervisor(on, ctrl))
    loop.source = _Source(ref)
    loop._step(0, 20.0)
    assert len(session.sent) == 1 and loop.handed_over is None
    st.euler_rad[0] = 1.7  # tipped past 90 deg
    loop._step(1, 20.001)
    assert len(session.sent) == 1, "the hand-over step's setpoint is not sent"
    assert loop.handed_over.kind == "tilt" and "supervisor hands the vehicle over" in loop.end_reason
    assert rec.n == 2, "the step is recorded"
    plain = FlightLoop(session, ctrl, None, FlightOutputs(rec), 60.0)
    assert plain.supervisor is None and plain.handed_over is None


def test_a_supervisor_that_never_acts_changes_nothing(cfg, on):
    """The paper's start-up and the early flight trigger neither a recovery nor a hand-over: with the supervisor
    on the run is bit for bit the one without it (so the paper's figures cannot depend on it)."""
    from offboard.runlog import summarize
    from offboard.sim import run_simulation

    off_run, on_run = (run_simulation(c, "ssnn-appc", 3.0, progress=False) for c in (cfg, on))
    assert np.array_equal(off_run.log, on_run.log) and on_run.supervision.recoveries == 0
    s_on, s_off = summarize(on_run), summarize(off_run)
    assert s_on["supervisor"] is True and s_off["supervisor"] is False and off_run.supervision is None
    assert s_on["handed_over_at_s"] is None and s_on["outcome"] is None, "3 s is shorter than the settle time"


def test_the_warm_up_leaves_the_controller_as_it_was(on):
    """supervisor.warm_up (issue 11: judge compiled before the flight) judges one step and resets the controller:
    what the controller does next is what a fresh one does, to the bit."""
    from offboard.supervisor import warm_up

    warmed, fresh = make_controller("ssnn-appc", on), make_controller("ssnn-appc", on)
    warm_up(on, warmed)
    state, ref = VehicleState(), Reference()
    state.position_m[:] = (0.3, -0.2, 1.5)
    for k in range(3):
        a, b = warmed.update(0.001 * k, state, ref), fresh.update(0.001 * k, state, ref)
        assert a.thrust_N == b.thrust_N and (a.torque_N_m == b.torque_N_m).all()
