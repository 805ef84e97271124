"""Issue 21, "the hold is flown": after a hand-over simbridge goes on flying the autopilot's hold (or LAND) in lockstep,
on its own clock, and the run folder's ``ending.json`` (simbridge ``--ending``) says where the flight ended.

The hand-over is forced: the supervisor on with max_position_error_m = 0.01 m (the paper flight's error is ~0.03 m at
10 s, when the limit is armed), the Simplex off (its default). Real processes, loopback, lockstep, bounded."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from simbridge.ending import HoldWatch

FORCED = ["--set", "supervisor.enabled=true", "--set", "supervisor.max_position_error_m=0.01"]


def _fly(tmp_path, personality: str, output: str, land: bool = False) -> tuple[dict, dict, np.ndarray]:
    from service_procs import Proc, free_port

    truth = tmp_path / "truth.csv"
    args = ["--sim", "--lockstep", "--personality", personality, "--udp", free_port(), "--output", output,
            "--mission", "paper", "--duration", "14", "--no-zenoh", "--out", tmp_path / "run", *FORCED,
            *(["--land"] if land else []), f"--sim-args=--truth {truth}"]
    with Proc("offboard", args, tmp_path, "service", timeout_s=400) as svc:
        svc.wait()
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    ending_path = tmp_path / "run" / "ending.json"
    assert ending_path.exists(), svc.stderr[-3000:]
    return s, json.loads(ending_path.read_text()), np.loadtxt(truth, delimiter=",", skiprows=1, ndmin=2)


@pytest.mark.parametrize("personality, output, mode", [("px4", "torque", "AUTO_LOITER"),
                                                        ("ardupilot", "attitude", "BRAKE")])
def test_a_forced_hand_over_ends_hovering_under_the_autopilots_hold(tmp_path, personality, output, mode):
    """Measured (both personalities): handed over at 10.0 s at 2.4 m/s and 7 deg of tilt; after 20 s of hold
    0.15 m from the hand-over point (0.93 m at most), no ground contact."""
    s, e, truth = _fly(tmp_path, personality, output)
    assert s["outcome"] == "handed_over" and s["handover_reason"].startswith("position_error"), s["outcome"]
    assert e["mode"] == mode and e["window_complete"] and e["ending"] == "hovering", e
    assert e["at_handover"]["speed_m_s"] > 1.0, "the hold had a moving vehicle to catch"
    assert e["flown_s"] == pytest.approx(20.0) and e["ground_contacts"] == [] and e["min_height_m"] > 3.0
    assert e["distance_from_handover_m"] < 0.5 and e["max_distance_from_handover_m"] < 1.5
    # the truth log goes on through the hold, on the scenario clock, and agrees with the ending
    assert truth[-1, 0] >= e["handed_over_at_scenario_s"] + 19.9
    assert np.linalg.norm(truth[-1, 1:4] - np.array(e["end_position_m"])) < 0.05


def test_a_forced_hand_over_to_land_ends_landed_and_disarmed_softly(tmp_path):
    """PX4 AUTO_LAND from 5 m: measured, on the ground 7.2 s after the hand-over at 0.91 m/s (the cascade's descent
    overshoots MPC_LAND_SPEED 0.7 m/s), auto-disarmed 2 s later (COM_DISARM_LAND)."""
    _, e, _ = _fly(tmp_path, "px4", "torque", land=True)
    assert e["mode"] == "AUTO_LAND" and e["ending"] == "landed" and not e["armed"] and e["on_ground"], e
    assert e["flown_s"] < 20.0, "the window closes at the disarm"
    assert len(e["ground_contacts"]) >= 1 and e["max_contact_speed_m_s"] <= 1.0, e["ground_contacts"]


def _state(z, vz, x=0.0):
    s = np.zeros(12)
    s[0], s[2], s[5] = x, z, vz
    return s


def test_the_ending_words_from_the_true_state():
    """A fall onto the floor at 3 m/s is a crash (the speed of the step before the contact: the floor zeroes it);
    a hold that stays put is hovering; one that drifts 2 m away is airborne."""
    crash = HoldWatch(20.0)
    crash.start(0.0, 0.0, _state(1.0, -3.0), "AUTO_LOITER", 0.0)
    for k, (z, vz) in enumerate([(0.5, -3.0), (0.003, -3.0), (0.0, 0.0)]):
        crash.observe(0.001 * (k + 1), _state(z, vz))
    e = crash.finish(0.003, _state(0.0, 0.0), armed=True, on_ground=True)
    assert e["ending"] == "crashed" and e["max_contact_speed_m_s"] == pytest.approx(3.0)
    assert e["ground_contacts"][0]["at_s"] == pytest.approx(0.003)

    hover = HoldWatch(20.0)
    hover.start(0.0, 0.0, _state(5.0, 0.0), "AUTO_LOITER", 0.0)
    hover.observe(1.0, _state(5.1, 0.0))
    assert not hover.due(19.0, True, False) and hover.due(20.0, True, False)
    assert hover.finish(20.0, _state(5.1, 0.0), True, False)["ending"] == "hovering"

    drift = HoldWatch(20.0)
    drift.start(0.0, 0.0, _state(5.0, 0.0), "AUTO_LOITER", 0.0)
    e = drift.finish(20.0, _state(5.0, 0.0, x=2.0), True, False)
    assert e["ending"] == "airborne" and math.isclose(e["distance_from_handover_m"], 2.0)
