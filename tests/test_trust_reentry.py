"""Re-entry is safe by construction (issue 23, item 2), full loop over loopback: simbridge in lockstep (with
``--truth``), between it and the service an on-path relay (:mod:`onpath`: its socket is the vehicle's address), and
a GCS-like pymavlink client on simbridge's own socket; each a process or thread the test starts and stops.

Each flight leaves offboard twice and re-enters: first a real mode change from the GCS (PX4: COMMAND_LONG
DO_SET_MODE to AUTO/LOITER and back to OFFBOARD; ArduPilot: SET_MODE to LOITER and back to GUIDED_NOGPS), then a
forged HEARTBEAT saying "hold" from the vehicle's own address (the vehicle never left offboard; its next own
HEARTBEAT says so). At 2e0221c the service restarted the reference from the mission's absolute start on each
re-entry: the paper mission, from (8, 0, 0) at t = 0, drove the vehicle into the ground (true max error 20.5 m PX4,
53.9 m ArduPilot), and a mission relative to the vehicle was dropped for an endless hover. Now, every built-in
mission and both personalities: the vehicle's true error (simbridge's truth against the recorded reference) stays
under 2 m, it never touches the ground, and after each re-entry the reference is the mission's own plan again, later
by the summary's ``mission_delay_s`` (nothing restarted, nothing skipped). The paper mission is flown with its first
loss inside its start-up and after it; the service pauses at the HEARTBEAT simbridge announces the hold with (it
took two, and the mission flew on meanwhile: docs/results/reentry.md).
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

from hostile import M, frame
from onpath import Relay
from service_procs import Proc, fly_through_relay, free_port, wait_for

from offboard.config import load_config
from offboard.mavlink.protocol import PX4Mode
from offboard.mission import builtin_mission, start_mission
from offboard.report import load_run

ENTERED = "armed and in OFFBOARD", "armed and in GUIDED_NOGPS"
MISSION_S = 20.0  # mission time flown (the re-joins and the time out of offboard come on top)
AP_LOITER, AP_GUIDED_NOGPS = 5, 20
PROGRESS = re.compile(r"t=\s*([0-9.]+)s /")
# bounds only, in wall time: a loaded 2-CPU machine ran the lockstep at a tenth of real time (5 s of flight in 50 s)
WAIT_S, FLIGHT_S = 600.0, 1500.0


def _progress_t(err: str) -> float:
    found = PROGRESS.findall(err)
    return float(found[-1]) if found else -1.0


def _gcs_mode(gcs, personality: str, hold: bool) -> None:
    """The GCS's mode change, as QGroundControl / MAVProxy send it."""
    if personality == "px4":
        main, sub = (4, 3) if hold else (6, 0)  # AUTO/LOITER, OFFBOARD
        gcs.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub,
                                  0, 0, 0, 0)
    else:
        gcs.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AP_LOITER if hold else AP_GUIDED_NOGPS)


def _forged_hold(personality: str, k: int) -> bytes:
    """A HEARTBEAT as the vehicle (sysid 1, compid 1) saying it is armed in hold."""
    armed = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if personality == "px4":
        return frame(M.MAVLink(None).heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, armed,
                                                      int(PX4Mode.AUTO_LOITER), M.MAV_STATE_ACTIVE), 1, 1, k)
    return frame(M.MAVLink(None).heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, armed,
                                                  AP_LOITER, M.MAV_STATE_ACTIVE), 1, 1, k)


def _script(personality: str, sim_port: int, log: dict, first_s: float = 5.0):
    """The two losses of offboard, each once the flight is far enough on (read from the service's progress): the
    first at ``first_s`` of mission time."""
    from pymavlink import mavutil

    def run(relay: Relay, svc: Proc) -> None:
        err = lambda: svc.stderr  # noqa: E731
        alive = lambda: svc.proc.poll() is None  # noqa: E731
        gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{sim_port}", source_system=250, source_component=190)
        try:
            if not wait_for(lambda: _progress_t(err()) >= first_s or not alive(), WAIT_S):
                return
            _gcs_mode(gcs, personality, hold=True)
            log["gcs_hold"] = wait_for(lambda: "left offboard" in err() or not alive(), 20.0)
            wait_for(lambda: not alive(), 1.0)  # out of offboard for a second of wall time
            for _ in range(3):  # (a datagram to a lockstep sim is read between steps: once is enough, thrice sure)
                _gcs_mode(gcs, personality, hold=False)
                if wait_for(lambda: "re-entered offboard" in err() or not alive(), 5.0):
                    break
            log["gcs_back"] = "re-entered offboard" in err()
            first = _progress_t(err())
            if not wait_for(lambda: _progress_t(err()) >= first + 4.0 or not alive(), WAIT_S):  # (the next line)
                return
            for k in range(3):
                relay.inject(_forged_hold(personality, 200 + k))
            log["forged"] = wait_for(lambda: err().count("re-entered offboard") >= 2 or not alive(), 60.0)
        finally:
            gcs.close()
    return run


def _fly(tmp, personality: str, mission: str, first_s: float = 5.0, ports: tuple[int, int] | None = None,
         controller: str = "ssnn-appc", mission_s: float = MISSION_S):
    """One flight with the two losses, the first at ``first_s``; ``ports`` (service, simbridge's own) or free ones."""
    port, sim_port = ports or (free_port(), free_port())
    relay = Relay(port, limit_s=FLIGHT_S)  # (its default 300 s of wall time ended loaded flights mid-way)
    relay.start()
    truth = tmp / "truth.csv"
    sim_args = ["--udp", port, "--target", f"127.0.0.1:{relay.address[1]}", "--bind", f"127.0.0.1:{sim_port}",
                "--lockstep", "--personality", personality, "--truth", truth, "--timeout", FLIGHT_S,
                "--after-handover-s", 2]  # (the truth to the last step is what is judged: the hold after it is not)
    log: dict = {}
    args = ["--udp", port, "--lockstep", "--output", "attitude", "--mission", mission, "--duration", mission_s,
            "--no-zenoh", "--out", tmp / "run", "--controller", controller]
    script = _script(personality, sim_port, log, first_s)
    code, summary, err = fly_through_relay(tmp, relay, sim_args, args, entered=ENTERED, attack=script, wait_s=WAIT_S,
                                           timeout_s=FLIGHT_S, join_s=60.0)
    return code, summary, err, log, truth


MODE_CHANGE = re.compile(r"t=([0-9.]+): mode (\S+) -> (\S+)")


def _held_at(sim_err) -> float | None:
    """When simbridge's autopilot first left offboard for its hold, on the service's clock (both count from the
    offboard entry)."""
    changes = [(float(t), a, b) for t, a, b in MODE_CHANGE.findall(sim_err.read_text())]
    entry = next((t for t, _, b in changes if b in ("OFFBOARD", "GUIDED_NOGPS")), None)
    held = next((t for t, a, b in changes if a in ("OFFBOARD", "GUIDED_NOGPS") and b in ("AUTO_LOITER", "LOITER")),
                None)
    return None if entry is None or held is None else held - entry


def _planned(run, mission: str, t: np.ndarray, delay_s: np.ndarray) -> np.ndarray:
    """The mission's own plan from the vehicle's position at the first offboard entry, at t - delay."""
    cfg = load_config("configs/paper.toml")  # (the service's default: the limits do not change a plan)
    cols, _ = load_run(run)
    start = [float(cols[f"ref_pos_{a}"][0]) for a in "xyz"]
    src = start_mission(builtin_mission(mission), cfg, 0.0, start)
    return np.array([src.state(float(x)).position_m for x in t - delay_s])


# The paper mission twice: its first loss inside the scenario's start-up (5 s: 1.4 m off at t = 0, converging at
# ~2 m/s, the envelope still wide) and after it (asked at 11 s; the service's progress lines come every 5 s, so it
# lands at ~15 s). Both reached 5.8-8.1 m of true error when a loss of offboard took two HEARTBEATs to believe (the
# mission flew on at 3.4 m/s, recorded, away from the vehicle the autopilot held; docs/results/reentry.md).
CASES = [("hover", 5.0), ("figure8", 5.0), ("square", 5.0), ("paper", 5.0), ("paper", 11.0)]


@pytest.mark.parametrize("personality", ["px4", "ardupilot"])
@pytest.mark.parametrize("mission, first_s", CASES, ids=[f"{m}-{f:g}s" for m, f in CASES])
def test_a_reentry_holds_then_rejoins_the_mission_without_touching_the_ground(tmp_path, personality, mission,
                                                                              first_s):
    code, s, err, log, truth_path = _fly(tmp_path, personality, mission, first_s)
    assert log.get("gcs_hold") and log.get("gcs_back") and log.get("forged"), (log, err[-3000:])
    assert code == 0, err[-3000:]
    assert s["offboard_reentries"] == 2, s["offboard_reentries"]
    rejoins = s["offboard_rejoins"]
    assert len(rejoins) == 2 and all(r["accepted"] for r in rejoins), rejoins
    # the GCS's hold is acted on at the HEARTBEAT simbridge announces it with, not a 1 Hz beat later (when the
    # mission flew on meanwhile, recorded, at the lockstep's pace: seconds of vehicle time)
    held = _held_at(tmp_path / "sim.err")
    assert held is not None and -0.01 <= rejoins[0]["left_s"] - held < 0.05, (held, rejoins[0]["left_s"])
    run = tmp_path / "run"
    cols, _ = load_run(run)
    t = np.asarray(cols["t_s"], float)
    assert np.all(np.diff(t) > 0), "the reference clock runs on across the re-entries"
    ref = np.stack([np.asarray(cols[f"ref_pos_{a}"], float) for a in "xyz"], axis=1)
    truth = np.loadtxt(truth_path, delimiter=",", skiprows=1, ndmin=2)
    true_p = np.stack([np.interp(t, truth[:, 0], truth[:, i]) for i in (1, 2, 3)], axis=1)
    err_true = np.linalg.norm(true_p - ref, axis=1)
    # the whole truth from take-off to the last step flown: never back on the ground (nor below 0.3 m)
    airborne = np.flatnonzero(truth[:, 3] > 0.5)
    flown = truth[airborne[0]:np.searchsorted(truth[:, 0], t[-1])]
    print(f"{personality} {mission}: true max error {err_true.max():.3f} m, lowest {flown[:, 3].min():.2f} m, "
          f"mission delay {s['mission_delay_s']:.2f} s, rejoins {[round(r['mission_delay_s'], 2) for r in rejoins]}")
    assert err_true.max() < 2.0, f"true max error {err_true.max():.2f} m at t = {t[np.argmax(err_true)]:.2f} s"
    assert flown[:, 3].min() > 0.3, f"down to {flown[:, 3].min():.2f} m at t = {flown[np.argmin(flown[:, 3]), 0]} s"
    # after each re-join the reference is the mission's own plan again, later by the time lost (not restarted)
    delay = np.zeros_like(t)
    for r in rejoins:
        delay[t >= r["reentered_s"]] += r["mission_delay_s"]
    back = np.zeros_like(t, dtype=bool)
    for k, r in enumerate(rejoins):
        end = rejoins[k + 1]["left_s"] if k + 1 < len(rejoins) else t[-1] + 1.0
        # the re-join is over, and so is every earlier one it may have resumed in the middle of
        start = max(rejoins[j]["left_s"] + sum(x["mission_delay_s"] for x in rejoins[j:k + 1]) for j in range(k + 1))
        back |= (t >= start + 0.01) & (t < end)
    assert back.sum() * np.median(np.diff(t)) > 2.0, "the flight went on past the re-joins"
    gap = np.linalg.norm(ref[back] - _planned(run, mission, t[back], delay[back]), axis=1)
    assert gap.max() < 1e-3, f"the reference is not the mission's plan after the re-join: {gap.max():.3f} m off"
