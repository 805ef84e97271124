"""The start-up allowance of the position-error limits (issue 21; offboard/control/startup_allowance.py): the law, the
supervisor's hand-over and the Simplex switch before ``arm_after_s``, and the run that used to be lost at the
instant the check armed."""

import math

import pytest

from conftest import ROOT
from offboard.config import load_config
from offboard.control.registry import make_controller
from offboard.control.startup_allowance import new_startup_state, startup_allowance_m
from offboard.control.types import Reference, VehicleState
from offboard.supervisor import Supervisor

ARM = 10.0


def _allow(t, err, state):
    return startup_allowance_m(t, err, ARM, state)


def test_the_first_half_is_unjudged_then_the_allowance_comes_down_to_nothing_at_arm_after_s():
    st = new_startup_state()
    assert _allow(0.0, 0.3, st) == math.inf and st[0] == 0.0, "the first step starts the start-up"
    assert _allow(4.99, 9.0, st) == math.inf, "the first half is not judged, whatever the error"
    assert _allow(5.0, 1.2, st) == pytest.approx(1.2), "at the midpoint: the error there"
    assert _allow(7.5, 5.0, st) == pytest.approx(0.6), "then linearly down from it (e_mid is kept)"
    assert _allow(9.999, 5.0, st) == pytest.approx(0.00024)
    for t in (ARM, 10.001, 30.0):
        assert _allow(t, 5.0, st) == 0.0, "none from arm_after_s on"
    late = new_startup_state()
    assert _allow(20.0, 3.0, late) == 0.0, "a flight (re)started after arm_after_s has none"
    nan = new_startup_state()
    _allow(0.0, 0.0, nan)
    assert _allow(6.0, math.nan, nan) == 0.0, "a non-finite error at the midpoint gives no allowance"
    prev, st = math.inf, new_startup_state()
    for k in range(1001):  # never growing over the start-up, 0 at its end
        a = _allow(k * 0.01, 1.0, st)
        assert 0.0 <= a <= prev
        prev = a
    assert prev == 0.0


def _supervisor(cfg):
    ctrl = make_controller("ssnn-appc", cfg)
    st, ref = VehicleState(), Reference()
    st.position_m[:] = ref.position_m[:] = (1.0, 2.0, 5.0)
    return Supervisor(cfg, ctrl), st, ref, ctrl.update(0.0, st, ref)


def _off(ref, st, metres):
    ref.position_m[:] = st.position_m
    ref.position_m[0] += metres


def test_the_supervisor_judges_the_second_half_of_the_start_up(on):
    sup, st, ref, out = _supervisor(on)
    m = on.supervisor.max_position_error_m
    assert sup.step(0.0, st, ref, out) is None  # on its reference
    cap = on.supervisor.startup_max_position_error_m
    _off(ref, st, cap - 0.01)
    assert sup.step(4.0, st, ref, out) is None, "2.99 m off in the first half: the start-up's"
    _off(ref, st, 0.4)
    assert sup.step(5.0, st, ref, out) is None  # the midpoint: e_mid = 0.4 m
    _off(ref, st, m + 0.4 * 0.5 - 0.01)  # at 7.5 s the allowance is 0.4 m x (10 - 7.5) / 5
    assert sup.step(7.5, st, ref, out) is None
    _off(ref, st, m + 0.4 * 0.2 + 0.01)  # at 9 s: 0.08 m
    h = sup.step(9.0, st, ref, out)
    assert h is not None and h.kind == "position_error" and h.t_s == 9.0, \
        "a run that leaves its path late in the start-up is handed over then, not when the loss is judged at 10 s"


def test_the_start_up_is_never_judged_above_its_cap(on):
    """Before arm_after_s the limit, allowance included, is never above [supervisor] startup_max_position_error_m
    (3 m; [outcome] loses a start-up at 4 m): in the first half, and in the second with a large e_mid."""
    cap = on.supervisor.startup_max_position_error_m
    assert on.supervisor.max_position_error_m < cap < on.outcome.startup_lost_threshold_m
    sup, st, ref, out = _supervisor(on)
    assert sup.step(0.0, st, ref, out) is None
    _off(ref, st, cap + 0.01)
    h = sup.step(2.0, st, ref, out)
    assert h is not None and h.kind == "position_error" and "start-up" in h.reason, h
    sup, st, ref, out = _supervisor(on)
    _off(ref, st, 2.9)
    assert sup.step(0.0, st, ref, out) is None and sup.step(5.0, st, ref, out) is None  # e_mid = 2.9 m
    _off(ref, st, cap + 0.01)  # under 1.5 + 2.9 x 0.9, above the cap
    assert sup.step(5.5, st, ref, out).kind == "position_error"


def test_a_start_up_far_off_at_its_midpoint_is_left_alone_while_it_converges(on):
    sup, st, ref, out = _supervisor(on)
    m = on.supervisor.max_position_error_m
    _off(ref, st, 1.4)
    assert sup.step(0.0, st, ref, out) is None
    _off(ref, st, 2.6)  # px4-pos flying the paper start-up: 2.6 m at 3 s, 1.43 m at 5 s, 0.92 m at 6 s
    assert sup.step(3.0, st, ref, out) is None
    _off(ref, st, 1.43)
    assert sup.step(5.0, st, ref, out) is None
    _off(ref, st, 0.92)
    assert sup.step(6.0, st, ref, out) is None
    _off(ref, st, m - 0.01)
    assert sup.step(9.99, st, ref, out) is None
    sup.start((0.0, 0.0, 0.0))  # a re-start: the start-up begins again at the next step (after arm_after_s: none)
    _off(ref, st, m + 0.01)
    assert sup.step(20.0, st, ref, out).kind == "position_error"


@pytest.fixture(scope="module")
def on():
    return load_config(ROOT / "configs" / "paper.toml", ["supervisor.enabled=true"])


# the run of issue 21's note: sih_autopilot.toml, ArduCopter's stock loop, rates, the square, x0.3 rate gains, 20 ms
# motors, -20 % thrust. It leaves the path from 9 s (0.52 m) to 2.33 m at 9.9 s; before the allowance nothing judged
# it until 10 s, where it was 2.70 m off: handed over and lost at the same instant (10.0 s).
DRIFT = ["simbridge.inner_loop=stock", "simbridge.personality=ardupilot", "scenario.output=rates",
         "scenario.mission=square", "simbridge.rate_gain_scale=0.3", "plant.motor_time_constant_s=0.02",
         "plant.thrust_max_N=16.0"]


@pytest.mark.parametrize("simplex", [False, True])
def test_a_run_that_drifts_off_before_10_s_is_caught_before_it_is_lost(simplex):
    from offboard.runlog import summarize
    from offboard.sim import run_simulation
    # with the Simplex, its saturation test off (it switches this run at 7.2 s): the error tests are what is tried
    cfg = load_config(ROOT / "configs" / "airframes" / "sih_autopilot.toml",
                      DRIFT + (["simplex.enabled=true", "simplex.max_saturation_duty=1.0"] if simplex else []))
    s = summarize(run_simulation(cfg, "ssnn-appc", 12.0, progress=False))
    assert s["lost_at_s"] is None and s["outcome"] != "lost", s["outcome"]
    if not simplex:
        assert s["outcome"] == "handed_over" and s["handed_over_at_s"] < ARM
        assert s["handover_reason"].startswith("position_error")
    else:
        sw = s["safety_switches"]  # measured: px4-pos at 9.385 s (predicted error), handed over at 9.69 s
        assert sw and sw[0]["at_s"] < ARM and set(sw[0]["reasons"]) & {"error", "predicted error"}, sw
        assert s["handed_over_at_s"] is None or s["handed_over_at_s"] > sw[0]["at_s"], "the switch comes first"
