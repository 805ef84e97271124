"""The Simplex switch under a disturbance x5 mid-flight (offboard/control/simplex.py; [disturbance] burst_*): the
whole (65) five times for 2 s from t = 17.5 s (about 6 m/s^2 and up to 1.8 rad/s^2, d_z down at ~5 m/s^2 so that
the 30 N of thrust is all used). SSNN-APPC alone is lost in it with the paper's envelope law (with paper.toml's
containment, not: the offline tests say both); with the Simplex px4-pos takes over, gives the vehicle
back, and the switch back holds (offline and in lockstep, torque and attitude outputs; in real time mostly: a
benchmark, bench/simplex_burst_realtime.py). Offline, then over MAVLink (the service and simbridge, lockstep and real time),
where simbridge's truth and its flown hold judge the flight. Real processes, loopback, bounded."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from offboard.config import load_config

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper.toml"
BURST = ["disturbance.burst_scale=5", "disturbance.burst_start_s=17.5", "disturbance.burst_duration_s=2"]
# every trigger (the switch's mechanics, as measured: a switch on saturation in the burst); with paper.toml's
# "flight" triggers the contained APPC flies the burst without one (the second offline test)
SIMPLEX = ["supervisor.enabled=true", "simplex.enabled=true", "simplex.triggers=all"]
# the paper's envelope law (paper.toml's containment and torque floor off): the offline switch tests below were
# measured with it, and it is what loses the APPC alone in the burst (with them it flies it: the last test here)
PAPER_LAW = ["envelope.contain_ratio=0", "envelope.saturated_floor_m=0", "controller.saturation_allocation=direction"]


def _offline(sets: list[str], duration_s: float = 24.0, law: list[str] = PAPER_LAW) -> dict:
    from offboard.runlog import summarize
    from offboard.sim import run_simulation

    cfg = load_config(PAPER, BURST + law + sets)
    return summarize(run_simulation(cfg, "ssnn-appc", duration_s, progress=False))


def test_offline_ssnn_appc_alone_is_lost_in_the_burst():
    """Measured: lost at 19.8 s (the tilt past 1.8 rad at 19.3 s, thrust saturated from 17.6 s)."""
    s = _offline([], 21.0)
    assert s["outcome"] == "lost" and 18.0 < s["lost_at_s"] < 21.0, (s["outcome"], s["lost_at_s"])


def test_offline_the_containment_flies_the_burst_without_a_safety_controller():
    """paper.toml as it ships (the containment and torque floor on; docs/results/stress-simplex.md section 8):
    SSNN-APPC alone is not lost in the burst. Measured: degraded, max 1.05 m (torque output). With the supervisor and
    the Simplex as they ship ([simplex] triggers = "flight"), nothing switches: max 0.92 m, the error never at the
    1.2 m error test. With every trigger the Simplex switches once (saturation, 19.18 s) and gives the vehicle back
    (20.94 s), max 0.92 m (0.49 m with the paper's law)."""
    alone = _offline([], 24.0, [])
    assert alone["outcome"] == "degraded" and alone["lost_at_s"] is None and alone["max_position_error_m"] < 1.5, alone
    shipped = _offline(["supervisor.enabled=true", "simplex.enabled=true"], 24.0, [])
    assert shipped["outcome"] == "degraded" and shipped["handed_over_at_s"] is None, shipped
    assert shipped["safety_switches"] == [] and shipped["max_position_error_m"] < 1.2, shipped
    both = _offline(SIMPLEX, 24.0, [])
    sw = both["safety_switches"]
    assert both["outcome"] == "degraded" and both["handed_over_at_s"] is None, both
    assert sw and sw[0]["back_at_s"] is not None and both["max_position_error_m"] < 1.5, (sw, both)


@pytest.mark.parametrize("attitude_rho", [4.0, 0.0])
def test_offline_the_switch_to_px4_pos_and_back_holds(attitude_rho):
    """Measured with the default back_attitude_rho_rad (4 rad): px4-pos from 19.207 s (saturation) to 20.208 s, then
    SSNN-APPC tracks (max error 0.49 m, during the burst; 0.02-0.04 m from 21.5 s). With 0 (the envelopes sized by
    px4-pos's attitude error, as before) the APPC breaks its attitude envelope 2 ms after it is given the vehicle
    and px4-pos takes it again (margin): that is what the restart of the attitude envelopes fixes."""
    s = _offline(SIMPLEX + [f"simplex.back_attitude_rho_rad={attitude_rho}"])
    sw = s["safety_switches"]
    assert s["handed_over_at_s"] is None and s["outcome"] == "degraded" and s["max_position_error_m"] < 1.5, s
    assert sw[0]["reasons"] and 17.5 < sw[0]["at_s"] < 20.0 and sw[0]["back_at_s"] is not None, sw
    if attitude_rho > 0:
        assert len(sw) == 1 and s["max_position_error_m"] < 0.8, sw
        assert s["rms_position_m"]["10-30"] < 0.2
    else:
        assert len(sw) >= 2 and sw[1]["at_s"] - sw[0]["back_at_s"] < 0.1 and "margin" in sw[1]["reasons"], sw


@pytest.mark.parametrize("trigger_s", [0.1, 0.0])
def test_offline_attitude_output_the_switch_back_holds(trigger_s):
    """The real-time flight's path, offline: the attitude output through simbridge's PX4 stock attitude loop. Before,
    this flight was handed over exactly as in real time (px4-pos 18.939-20.554 s, again from 20.691 s on predicted
    tilt, handed over at 22.06 s at 1.5 m): the APPC's first Theta_d after the switch back asked 1.4 rad, the stock
    loop slewed to it at 4-5 rad/s, and the prediction (those rates held 0.2 s) passed 1.45 rad in 0.14 s. Measured
    now (the position filter restarting at its own input, tilt_trigger_s = 0.1 s): one switch, 18.939-20.554 s, then
    SSNN-APPC to the end, max error 0.595 m (during the burst), 0.03 m at 24 s, degraded. With the tilt tests
    instant (0) the one-step prediction still takes the vehicle back at 20.702 s and it is handed over at 21.88 s:
    the persistence is what this test sees."""
    s = _offline(SIMPLEX + ["scenario.output=attitude", f"simplex.tilt_trigger_s={trigger_s}"])
    sw = [w for w in s["safety_switches"] if w["at_s"] >= 10.0]
    assert sw and 17.5 < sw[0]["at_s"] < 20.0 and sw[0]["back_at_s"] is not None, sw
    if trigger_s > 0:
        assert len(sw) == 1 and s["handed_over_at_s"] is None and s["outcome"] == "degraded", (s["outcome"], sw)
        assert s["max_position_error_m"] < 0.8 and s["ran_to_end"] and not s["nonfinite"], s["max_position_error_m"]
    else:
        assert len(sw) >= 2 and sw[1]["at_s"] - sw[0]["back_at_s"] < 0.3 and "predicted tilt" in sw[1]["reasons"], sw
        assert s["outcome"] == "handed_over", s["outcome"]


def _fly(tmp_path, lockstep: bool, duration_s: float, output: str = "torque",
         allow_hand_over: bool = False) -> tuple[dict, dict, np.ndarray, str]:
    from service_procs import Proc, free_port

    truth = tmp_path / "truth.csv"
    sets = SIMPLEX + BURST
    args = (["--sim"] + (["--lockstep"] if lockstep else []) + [
        "--udp", free_port(), "--output", output, "--mission", "paper", "--duration", duration_s, "--no-zenoh",
        "--out", tmp_path / "run", f"--sim-args=--truth {truth}"] + [a for kv in sets for a in ("--set", kv)])
    with Proc("offboard", args, tmp_path, "service", timeout_s=600) as svc:
        code = svc.wait()
    if not lockstep:
        _real_time_or_skip(svc.stderr, tmp_path / "run" / "summary.json")
    assert code == 0 or (allow_hand_over and "supervisor hands the vehicle over" in svc.stderr), svc.stderr[-3000:]
    run = tmp_path / "run"
    s = json.loads((run / "summary.json").read_text())
    ending = json.loads((run / "ending.json").read_text())
    return s, ending, np.loadtxt(truth, delimiter=",", skiprows=1, ndmin=2), svc.stderr


REAL_TIME_FLOOR_HZ = 200.0  # below this the 1 kHz controller was not flown in real time (measured pass: 241-420 Hz)


def _real_time_or_skip(err: str, summary: Path) -> None:
    """Skip (not pass) a real-time flight the machine could not give real time: the service says how many states it
    stepped in each 5 s when it falls behind, and summary.json its mean loop rate (``loop_rate_hz``: the only word
    when the flight ends in its first 5 s). Measured on the loaded 2-core machine: 44-52 Hz at a 1-min load of 31,
    where the flight tips at start-up or is handed over at 10.7 s; 20 Hz at a load of 12, tipped at 1.1 s and handed
    over at 1.3 s, with no 5 s report yet; both before any burst: no verdict on the switch."""
    rates = [float(m) for m in re.findall(r"in the last 5 s \(([0-9.]+) Hz\)", err)]
    if summary.is_file():
        mean = json.loads(summary.read_text()).get("loop_rate_hz")
        rates += [float(mean)] if mean is not None else []
    if rates and min(rates) < REAL_TIME_FLOOR_HZ:
        pytest.skip(f"the flight loop stepped at {min(rates):.0f} Hz (< {REAL_TIME_FLOOR_HZ:.0f}): no real time here")


def _true_error(truth: np.ndarray, t0_s: float, t1_s: float) -> float:
    """The largest true position error against (64) over [t0_s, t1_s) of the scenario clock (truth.csv: t, p, ...)."""
    from offboard.model.scenario import PaperReference
    from offboard.control.types import Reference

    ref, worst = PaperReference(), 0.0
    buf = Reference()
    for row in truth[(truth[:, 0] >= t0_s) & (truth[:, 0] < t1_s)][::10]:
        worst = max(worst, float(np.linalg.norm(row[1:4] - ref.sample(float(row[0]), buf).position_m)))
    return worst


def _story(s: dict, ending: dict, truth: np.ndarray, err: str, run: Path) -> list[dict]:
    """What every MAVLink flight of the burst must show: one switch to px4-pos and back, reported in summary.json,
    on the console and in the figure; no hand-over; simbridge's true flight near the path and never on the ground."""
    early = [w for w in s["safety_switches"] if w["at_s"] < 10.0]  # the start-up's (real time: measured 0.46-9.0 s)
    sw = [w for w in s["safety_switches"] if w["at_s"] >= 10.0]
    assert s["simplex"] is True and len(sw) == 1 and sw[0]["back_at_s"] is not None, sw
    assert all(w["back_at_s"] is not None and w["back_at_s"] < 10.0 for w in early), early
    assert 17.5 < sw[0]["at_s"] < 20.0 and sw[0]["back_at_s"] - sw[0]["at_s"] >= 1.0, sw
    assert s["outcome"] == "degraded" and s["handed_over_at_s"] is None and s["ran_to_end"] and not s["nonfinite"]
    assert "simplex: px4-pos took over at" in err and (run / "figures" / "simplex_switch.png").stat().st_size > 0
    assert _true_error(truth, 10.0, 17.5) < 0.3 and _true_error(truth, 17.5, sw[0]["at_s"] + 3.0) < 1.5
    assert _true_error(truth, sw[0]["back_at_s"] + 2.0, s["duration_s"]) < 0.15, "back on the path under SSNN-APPC"
    assert ending["ground_contacts"] == [] and ending["ending"] in ("hovering", "airborne"), ending
    assert ending["min_height_m"] > 5.0 and float(truth[truth[:, 0] > 5.0, 3].min()) > 2.0, "never near the ground"
    return sw


def test_over_mavlink_lockstep_the_burst_is_switched_to_px4_pos_and_back(tmp_path):
    """Lockstep, PX4 personality, torque output; after the flight the service hands the vehicle to its hold and
    simbridge flies it (ending.json)."""
    s, ending, truth, err = _fly(tmp_path, True, 24)
    _story(s, ending, truth, err, tmp_path / "run")


def test_over_mavlink_lockstep_with_the_attitude_output_the_switch_back_holds(tmp_path):
    """The real-time flight's case (attitude output: simbridge's PX4 stock attitude loop flies the setpoints), in
    lockstep so that it does not depend on the machine's speed: the switch in the burst, the switch back, no second
    switch, no hand-over, back on the path under SSNN-APPC, the hold flown after the flight."""
    s, ending, truth, err = _fly(tmp_path, True, 24, "attitude")
    _story(s, ending, truth, err, tmp_path / "run")


def test_over_mavlink_in_real_time_the_burst_is_switched_to_px4_pos_and_the_vehicle_kept_airborne(tmp_path):
    """Real time, the same flight with the attitude output (on a loaded 2-core machine the 1 kHz torque loop steps
    at ~250 Hz and flips the vehicle at 6.6 s, before any burst: measured). The switch back is asserted in lockstep
    (the test above) and offline, where the machine's speed does not enter; in real time it is a benchmark
    (bench/simplex_burst_realtime.py): measured, 7 flights given real time (mean loop 114-914 Hz), 5 switched back
    and held (degraded, true error <= 0.67 m), 1 was never given back (px4-pos to the end, degraded, 1.24 m), 1 was
    taken again on margin 0.47 s after the switch back and handed over at 21.47 s (true error <= 1.28 m)
    (docs/results/stress-simplex.md section 4). What this test holds is the safety story, in every one of them: the
    switch in the burst, nothing non-finite, never lost, the true error < 2 m, never near the ground, the folder
    telling it. Skipped (not passed) when the loop fell below REAL_TIME_FLOOR_HZ."""
    s, ending, truth, err = _fly(tmp_path, False, 24, "attitude", allow_hand_over=True)
    sw = [w for w in s["safety_switches"] if w["at_s"] >= 10.0]
    assert s["simplex"] is True and sw and 17.5 < sw[0]["at_s"] < 20.0, sw
    assert s["outcome"] in ("degraded", "handed_over") and not s["nonfinite"], s["outcome"]
    assert s["handed_over_at_s"] is None or s["handed_over_at_s"] > sw[0]["at_s"], s["handed_over_at_s"]
    assert "simplex: px4-pos took over at" in err and (tmp_path / "run" / "figures" / "simplex_switch.png").exists()
    assert _true_error(truth, 10.0, 17.5) < 0.3 and _true_error(truth, 17.5, s["duration_s"]) < 2.0
    assert float(truth[truth[:, 0] > 5.0, 3].min()) > 2.0, "never near the ground"
