"""The fast step in lockstep (simbridge --lockstep-fast-step, the service's [estimator] fast_step_hz): a setpoint
buys one fast step whatever the estimate's rate, the estimate comes on the [noise] schedule inside the steps, stamped
with its own time, and every answer carries SYSTEM_TIME; the service's decoder steps on each new clock and takes an
estimate only when one came."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from offboard.config import load_config  # noqa: E402
from offboard.paths import CONFIG_DIR  # noqa: E402
from offboard.service.decoder import StateDecoder  # noqa: E402
from simbridge.bridge import SimBridge  # noqa: E402
from simbridge.options import BridgeOptions  # noqa: E402
from service_procs import Proc, free_port  # noqa: E402


def _bridge(rate_hz: float, jitter: float, period_s: float) -> SimBridge:
    cfg = load_config(CONFIG_DIR / "airframes" / "x500.toml",
                      [f"noise.state_rate_hz={rate_hz:g}", f"noise.jitter={jitter:g}", "noise.seed=3"])
    return SimBridge(BridgeOptions(lockstep=True, lockstep_period_s=period_s, lockstep_fast_step=True), cfg)


def _answers(bridge: SimBridge, n: int) -> list[tuple[int, int | None]]:
    """(SYSTEM_TIME's time_boot_ms, the estimate's ATTITUDE time_boot_ms or None) of n lockstep periods."""
    got: list = []

    def send_many(msgs, fields=()):
        clock = [m.time_boot_ms for m in msgs if m.get_type() == "SYSTEM_TIME"]
        got.append((clock, fields))

    def send_state(msgs, attitude, position):
        send_many(msgs, (attitude, position))

    bridge.link.send_many, bridge.link.send_state = send_many, send_state
    for _ in range(n):
        bridge.lockstep_period()
    out = []
    for clock, fields in got:
        assert len(clock) == 1  # every answer: the clock, once
        att = fields[0][0] if fields else None
        if fields:
            assert fields[0][0] == fields[1][0]  # ATTITUDE and LOCAL_POSITION_NED of one estimate
        out.append((clock[0], att))
    return out


def test_a_setpoint_buys_one_fast_step_and_the_estimate_comes_on_its_schedule():
    b = _bridge(50.0, 0.3, 0.002)
    try:
        ans = _answers(b, 2000)  # 4 s
    finally:
        b.link.close()
    clocks = np.array([c for c, _ in ans])
    assert np.array_equal(np.diff(clocks), np.full(len(clocks) - 1, 2))  # 2 ms a setpoint, at 50 Hz too
    est = [(c, a) for c, a in ans if a is not None]
    assert all(c - 2 < a <= c for c, a in est)  # stamped with its own time, inside the period that bought it
    gaps = np.diff([a for _, a in est])
    assert 18.0 < gaps.mean() < 22.0  # 50 Hz
    assert gaps.min() >= 13 and gaps.max() <= 27 and gaps.std() > 2.0  # spread by +-30 % of the period


def test_a_stream_faster_than_the_step_gives_the_newest_estimate_each_step():
    b = _bridge(250.0, 0.0, 0.01)
    try:
        ans = _answers(b, 200)
    finally:
        b.link.close()
    assert all(a is not None and c - 4 < a <= c for c, a in ans)


def test_the_decoder_steps_on_each_new_clock_and_takes_an_estimate_only_when_one_came():
    d = StateDecoder(fast_step=True)
    att, pos = (0.0,) * 6, (0.0, 0.0, -1.0, 0.0, 0.0, 0.0)
    assert d.accept("ATTITUDE", 10, att) and d.accept("LOCAL_POSITION_NED", 10, pos)
    d.tick(12)
    assert d.fresh(True) and d.new_estimate and d.clock_ms == 12
    from offboard.control.types import VehicleState

    st = VehicleState()
    assert d.take(st) == 10
    assert not d.fresh(True) and not d.new_estimate
    d.tick(12)  # the same clock again (a wall-clock SYSTEM_TIME): no step
    assert not d.fresh(True)
    d.tick(14)
    assert d.fresh(True) and not d.new_estimate  # a step on the prediction, no estimate
    d.take(st)
    assert d.accept("ATTITUDE", 15, att) and d.accept("LOCAL_POSITION_NED", 15, pos)
    d.tick(16)
    assert d.fresh(True) and d.new_estimate
    assert not StateDecoder().fast_step and StateDecoder().clock_ms == -1


@pytest.mark.slow
def test_the_service_flies_the_fast_step_in_lockstep_at_its_own_rate(tmp_path):
    """`--sim --lockstep` with [estimator] fast_step_hz = 500 on a 50 Hz, 30 %-jitter estimate: simbridge is started
    with --lockstep-fast-step, the service steps every 2 ms of vehicle time (not every estimate's 20 ms), and the
    take-off tracks."""
    args = ["--sim", "--lockstep", "--udp", free_port(), "--config", CONFIG_DIR / "airframes" / "x500.toml",
            "--output", "torque", "--mission", "figure8", "--duration", "6", "--out", tmp_path / "run", "--no-zenoh",
            "--set", "noise.state_rate_hz=50", "--set", "noise.jitter=0.3", "--set", "estimator.fast_step_hz=500",
            "--set", "estimator.delay_s=0.005", "--set", "estimator.jerk_intensity=3",
            "--set", "estimator.blend_s=[0.05, 0.0]", "--sim-args=--after-handover-s 0"]
    with Proc("offboard", args, tmp_path, "service", timeout_s=600) as svc:
        code = svc.wait()
    err = svc.stderr
    assert code == 0, err[-3000:]
    assert "--lockstep-fast-step" in err and "--lockstep-period-ms 2" in err, err[:2000]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert 5.9 < s["sim_s"] < 6.1 and not s["nonfinite"] and s["deadline_misses"] == 0
    from offboard.report import load_run

    cols, _ = load_run(tmp_path / "run")
    t = np.asarray(cols["t_s"], dtype=float)
    # the recorder logs every 10 ms of vehicle time; the flight's setpoints: one per 2 ms (plus preflight's)
    assert s["setpoints_sent"] >= 0.95 * 6.0 * 500, s["setpoints_sent"]
    assert np.all(np.isfinite(cols["thrust_N"])) and t[-1] > 5.8
    e = np.hypot(np.asarray(cols["e_pos_x"], float), np.asarray(cols["e_pos_y"], float))
    assert np.max(e[t > 3.0]) < 0.3, "the take-off and the first metres of figure8 track"
