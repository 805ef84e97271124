"""simbridge's lockstep fold (simbridge/fold.py): a period's plant steps taken in one compiled call where the
autopilot's per-step round is idle fly the bits of the per-step round: the same states, estimates, answers, streams
and truth rows, through take-off, flight under changing actuator setpoints, a descent to the ground (where the round
has work: the fold stops) and auto-disarm. In process, no socket traffic (the link's send is recorded)."""

from __future__ import annotations

import numpy as np

from offboard.mavlink.protocol import PX4Mode
from offboard.paths import CONFIG_DIR
from simbridge.autopilot.behaviours import OFFBOARD
from simbridge.autopilot.setpoints import KIND_ACTUATOR, Setpoint
from simbridge.bridge import SimBridge
from simbridge.options import STREAM_IDS, BridgeOptions


def _bridge(tmp_path, name: str, fold: bool) -> tuple[SimBridge, list]:
    o = BridgeOptions(config=CONFIG_DIR / "airframes" / "x500.toml", overrides=("noise.state_rate_hz=250",),
                      lockstep=True, target=("127.0.0.1", 9), after_handover_s=0.0,
                      truth_path=tmp_path / f"{name}.csv")
    b = SimBridge(o)
    ap = b.autopilot
    sent: list = []
    b.link.send_state = lambda box, att, pos: sent.append((tuple(m.get_msgId() for m in box), att, pos))
    b.link.send_many = lambda box, *a: sent.extend(("many", m.get_msgId()) for m in box)
    b._fold.enabled = fold and b._fold.enabled
    ap.set_stream_interval(STREAM_IDS["ATTITUDE_TARGET"], 7)  # a sim-time stream due inside some periods
    ap.armed = True
    ap.custom_mode = int(PX4Mode.OFFBOARD)
    ap.behaviour = b._behaviour = OFFBOARD
    b.vehicle.start_scenario()  # (65) on the scenario clock, and the truth rows
    return b, sent


def _fly(b: SimBridge, periods: int) -> list:
    """Take off, fly changing actuator setpoints, come down to the ground; every state after each period."""
    ap, v = b.autopilot, b.vehicle
    rng = np.random.default_rng(5)
    states = []
    for k in range(periods):
        hover = 0.5917
        thrust = hover + 0.08 if k < 400 else (hover + 0.01 * rng.normal() if k < 1400 else 0.3)
        c = tuple(float(x) for x in 0.002 * rng.normal(size=3))
        ap.setpoint = Setpoint(KIND_ACTUATOR, ap.t, thrust=thrust, torque_norm_frd=c)
        ap.last_setpoint_s = ap.t
        b.lockstep_period()
        states.append(np.concatenate([v.x, [v.steps, ap.armed, ap.took_off]]))
    return states


def test_the_fold_flies_the_per_step_rounds_bits(tmp_path):
    folded, sent_f = _bridge(tmp_path, "folded", True)
    plain, sent_p = _bridge(tmp_path, "plain", False)
    assert folded._fold.enabled and not plain._fold.enabled
    taken = []
    run = folded._fold.run
    folded._fold.run = lambda n: taken.append(run(n)) or taken[-1]
    a, b = _fly(folded, 3000), _fly(plain, 3000)
    np.testing.assert_array_equal(np.array(a), np.array(b))
    assert sent_f == sent_p
    assert sum(taken) > 0.4 * folded.vehicle.steps  # it folded (the rest: streams, truth rows, the ground)
    assert sum(STREAM_IDS["ATTITUDE_TARGET"] in s[0] for s in sent_p if s[0] != "many") > 100  # due in flight
    assert np.array(a)[:, 2].max() > 1.0 and a[-1][2] == 0.0  # flew, and came down to the ground
    assert not folded.autopilot.armed and not plain.autopilot.armed  # auto-disarm on the ground, in both
    np.testing.assert_array_equal(np.array(folded.truth), np.array(plain.truth))
    assert len(folded.truth) > 100
