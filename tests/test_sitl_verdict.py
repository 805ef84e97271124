"""What a real-SITL test makes of a starved loop (tests/sitl_verdict.py), on stand-in flights: no SITL is run.

A failure at a healthy loop rate fails; a starved failure is flown again in real time, then skipped if starved
again (the rates in the reason); a starved pass warns; a flight that left no record is not excused.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import sitl_verdict


def record(run, steps_hz: float | None, factor: float = 5.0, pause_s: float = 0.01) -> None:
    """A run folder as the service leaves it: summary.json's loop figures, controller.csv's step times (one long
    pause of ``pause_s`` in the middle)."""
    run.mkdir(parents=True)
    summary = {} if steps_hz is None else {"loop_rate_hz": steps_hz * factor, "realtime_factor": factor}
    (run / "summary.json").write_text(json.dumps(summary))
    t = np.concatenate([np.arange(0.0, 10.0, 0.01), 10.0 + pause_s + np.arange(0.0, 10.0, 0.01)])
    np.savetxt(run / "controller.csv", t, header="t_s", comments="", fmt="%.4f")


class StandIn:
    """A Vehicle's two methods fly_trusted uses, without a SITL: the speed-up it is at, and how often it slowed."""

    def __init__(self, speedup: float = 5.0):
        self.speedup, self.slowed = speedup, 0

    def current(self):
        return self

    def slow_down(self) -> bool:
        if self.speedup <= 1.0:
            return False
        self.speedup, self.slowed = 1.0, self.slowed + 1
        return True


def flights(*plan):
    """``fly`` for fly_trusted: the n-th flight records plan[n] = (steps_hz, pause_s, passes)."""
    flown = []

    def fly(v, run):
        steps_hz, pause_s, passes = plan[len(flown)]
        record(run, steps_hz, pause_s=pause_s)
        flown.append(v.speedup)
        return {"passes": passes, "at": v.speedup, "run": run}

    def check(f):
        assert f["passes"], "the controller lost it"
    return fly, check, flown


def test_health_from_the_services_own_figures(tmp_path):
    record(tmp_path / "a", 133.0, factor=1.0)
    record(tmp_path / "b", 19.7, factor=4.88)
    record(tmp_path / "c", 90.0, pause_s=1.4)
    a, b, c = (sitl_verdict.loop_health(tmp_path / n) for n in "abc")
    assert a.steps_hz == pytest.approx(133.0) and not a.starved
    assert b.steps_hz == pytest.approx(19.7) and b.starved
    assert c.longest_pause_s == pytest.approx(1.41, abs=0.01) and c.starved  # a healthy mean, one long stall
    assert "starved" in b.text() and "20 steps a second" in b.text()


def test_health_of_a_yardstick_run_from_its_rows(tmp_path):
    record(tmp_path / "own", None)  # no loop figures in its summary: its rows, 100 a second here
    h = sitl_verdict.loop_health(tmp_path / "own")
    assert h.steps_hz == pytest.approx(100.0, rel=0.01) and not h.starved
    h = sitl_verdict.loop_health(tmp_path / "nothing")
    assert h.steps_hz is None and not h.starved


def test_a_loss_at_a_healthy_rate_fails_at_once(tmp_path):
    v = StandIn()
    fly, check, flown = flights((120.0, 0.01, False))
    with pytest.raises(AssertionError, match="the controller lost it"):
        sitl_verdict.fly_trusted(v, fly, check, tmp_path)
    assert flown == [5.0] and v.slowed == 0


def test_a_starved_loss_is_flown_again_in_real_time_and_judged_there(tmp_path):
    v = StandIn()
    fly, check, flown = flights((15.0, 0.8, False), (130.0, 0.1, True))
    assert sitl_verdict.fly_trusted(v, fly, check, tmp_path)["at"] == 1.0
    assert flown == [5.0, 1.0] and v.slowed == 1
    fly, check, flown = flights((15.0, 0.8, False), (130.0, 0.1, False))  # healthy at x1 and lost: a failure
    with pytest.raises(AssertionError, match="the controller lost it"):
        sitl_verdict.fly_trusted(StandIn(), fly, check, tmp_path / "again")


def test_starved_twice_is_no_verdict_and_says_why(tmp_path):
    fly, check, flown = flights((15.0, 0.8, False), (25.0, 0.6, False))
    with pytest.raises(pytest.skip.Exception, match=r"starved.*x5: starved loop: 15 steps.*x1: starved loop: 25 steps"):
        sitl_verdict.fly_trusted(StandIn(), fly, check, tmp_path)
    fly, check, flown = flights((15.0, 0.8, False))  # already real time: no slower speed-up to try
    with pytest.raises(pytest.skip.Exception, match="x1: starved loop: 15 steps"):
        sitl_verdict.fly_trusted(StandIn(1.0), fly, check, tmp_path / "x1")
    assert flown == [1.0]


def test_a_starved_pass_passes_with_a_warning(tmp_path):
    fly, check, flown = flights((20.0, 0.3, True))
    with pytest.warns(sitl_verdict.StarvedLoopWarning, match="20 steps a second"):
        sitl_verdict.fly_trusted(StandIn(), fly, check, tmp_path)
    assert flown == [5.0]


def test_no_record_is_no_excuse(tmp_path):
    """A flight that failed before it flew (no summary, no rows): its failure stands."""
    def fly(v, run):
        return {"passes": False, "run": run}

    def check(f):
        assert f["passes"], "the service exited 1"

    v = StandIn()
    with pytest.raises(AssertionError, match="exited 1"):
        sitl_verdict.fly_trusted(v, fly, check, tmp_path)
    assert v.slowed == 0
