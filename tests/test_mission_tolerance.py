"""Issue 21: "tracked: within the mission's tolerance, set in the mission file". A mission's
``tracked_max_error_m`` replaces [outcome]'s for the runs that fly it, offline and in the service; a bad one is
refused as the file is read, or before the flight when it is not below the lost threshold."""

import dataclasses

import pytest

from offboard.config import ConfigError, load_config
from offboard.mission import (Hover, Mission, Takeoff, judged_by_mission, load_mission, mission_from_dict,
                              mission_to_dict)
from offboard.runlog import summarize
from offboard.sim import run_simulation

from service_procs import ROOT, free_port
from test_trust_inputs import _one_line_error, _run

X500 = ROOT / "configs" / "airframes" / "x500.toml"
HOVER = '[[segment]]\nkind = "takeoff"\naltitude_m = 2.0\n[[segment]]\nkind = "hover"\nduration_s = 11.0\n'


def _mission(tol):
    return Mission((Takeoff(2.0), Hover(11.0)), name="tol", tracked_max_error_m=tol)


def test_the_file_key_is_read_checked_and_round_trips(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text("[mission]\ntracked_max_error_m = 0.25\n" + HOVER)
    m = load_mission(path)
    assert m.tracked_max_error_m == 0.25
    assert mission_from_dict(mission_to_dict(m)) == m
    assert "tracked_max_error_m" not in mission_to_dict(load_mission("hover"))["mission"]  # unset: not written
    for bad in ("0.0", "-1.0", "1000.0", '"wide"', "inf"):
        path.write_text(f"[mission]\ntracked_max_error_m = {bad}\n" + HOVER)
        with pytest.raises(ConfigError, match="tracked_max_error_m"):
            load_mission(path)


def test_judged_by_mission_replaces_only_the_tolerance():
    cfg = load_config(X500)
    assert judged_by_mission(cfg, None) is cfg
    assert judged_by_mission(cfg, load_mission("figure8")) is cfg  # the built-ins set none
    judged = judged_by_mission(cfg, _mission(0.2))
    assert judged.outcome.tracked_max_error_m == 0.2
    assert judged.outcome == dataclasses.replace(cfg.outcome, tracked_max_error_m=0.2)
    assert judged.supervisor == cfg.supervisor and judged.model == cfg.model
    with pytest.raises(ConfigError, match="below \\[outcome\\] lost_threshold_m = 2 m"):
        judged_by_mission(cfg, _mission(2.0))


def test_the_same_flight_is_tracked_or_degraded_by_its_missions_tolerance():
    """One hover, noiseless on x500 (its largest error after the start-up is ~0.06 m): tracked at [outcome]'s
    0.5 m and at a 0.2 m mission tolerance, degraded at 0.01 m, with the tolerance named in the reason."""
    cfg = load_config(X500, ["noise.profile=none"])
    runs = {tol: summarize(run_simulation(cfg, "ssnn-appc", None, progress=False, mission=_mission(tol)))
            for tol in (None, 0.2, 0.01)}
    worst = runs[None]["max_position_error_m"]
    assert 0.01 < worst < 0.2, worst
    assert [runs[t]["tracking_rule"]["tracked_max_error_m"] for t in runs] == [0.5, 0.2, 0.01]
    assert runs[None]["outcome"] == runs[0.2]["outcome"] == "tracked"
    assert runs[0.01]["outcome"] == "degraded"
    assert any("not below the tolerance 0.01 m" in r for r in runs[0.01]["degraded_reasons"])
    assert runs[0.01]["max_position_error_m"] == worst  # the same flight: only the judgement differs


@pytest.mark.parametrize("where", ["simulate", "service"])
def test_a_tolerance_not_below_the_lost_threshold_is_a_one_line_error(tmp_path, where):
    path = tmp_path / "wide.toml"
    path.write_text("[mission]\ntracked_max_error_m = 3.0\n" + HOVER)
    if where == "simulate":
        out = _run("offboard", ["simulate", "--mission", path, "--duration", 1, "--out", tmp_path / "run", "--quiet"])
        _one_line_error(out, "tracked_max_error_m", "lost_threshold_m")
    else:
        out = _run("offboard", ["--udp", free_port(), "--mission", path, "--no-zenoh", "--out", tmp_path / "run",
                                "--set", "service.connect_timeout_s=3"])
        _one_line_error(out, "tracked_max_error_m", "the vehicle was not touched")
