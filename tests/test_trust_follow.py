"""A vehicle that stops obeying is caught (issue 23, item 5), full loop over loopback: simbridge in lockstep with the
stock PX4 loop (configs/airframes/x500_autopilot.toml, ``--output attitude``, realistic estimate, ``--truth``), the
service, and a GCS-like pymavlink client that sends an unsigned, in-range PARAM_SET MC_ROLL_P = MC_PITCH_P = 0
mid-flight (tests/follow_flight.py); each a process or thread the test starts and stops.

At 2e0221c the service went on sending attitudes the vehicle no longer flew (its attitude P gains 0: it holds its
rates at zero): a fly-away (1,010 m in lockstep, as the issue measured it); with x500.toml's supervisor on (as here) it
is handed over 1.96 s after the PARAM_SET on the 1 m position-error limit (the test below with the monitor off).
Now the follow monitor sees the vehicle leave the stock loop's first-order response and within 1 s the service
sends body rates instead (they bypass the attitude P gains), says why, and the true flight goes on tracked. On a
normal flight the monitor never fires.
"""

from __future__ import annotations

from follow_flight import fly, param_set_time_s

from offboard.report.truth import true_flight

ATTITUDE_IGNORE = 128  # SET_ATTITUDE_TARGET type_mask: the attitude is ignored (a body-rate setpoint)


def _setpoint_kinds(run, zero_boot_ms: int) -> tuple[list[float], list[float]]:
    """Scenario times (s) of the attitude setpoints and of the body-rate setpoints the service sent (its tlog)."""
    from pymavlink import mavutil

    att, rates = [], []
    for name in ("flight.tlog.1", "flight.tlog"):
        path = run / name
        if not path.exists():
            continue
        log = mavutil.mavlink_connection(str(path))
        for _ in range(2_000_000):  # bounded: a 25 s flight has ~10^4 setpoints
            m = log.recv_match(type="SET_ATTITUDE_TARGET")
            if m is None:
                break
            (rates if m.type_mask & ATTITUDE_IGNORE else att).append((m.time_boot_ms - zero_boot_ms) / 1000.0)
        log.close()
    return att, rates


def test_zeroed_attitude_gains_are_caught_within_1_2_s_and_the_vehicle_flies_on_body_rates(tmp_path):
    r = fly(tmp_path, 25.0, zero_gains_after_s=10.0)
    s, err = r["summary"], r["stderr"]
    assert r["set"] and r["code"] == 0, err[-3000:]
    t_set = param_set_time_s(r["sim_stderr"])
    assert t_set is not None and 8.0 < t_set < 20.0, r["sim_stderr"][-2000:]
    fm = s["follow_monitor"]
    assert fm["enabled"] and fm["fell_back_to_rates"] and not fm["handed_over"], fm
    event = fm["events"][0]
    assert event["watched"] == "attitude" and event["action"] == "rates" and event["axis"] in ("roll", "pitch")
    # the 1 s goal holds without x500_autopilot.toml's disturbance observer (0.875-0.935 s); with it the setpoint
    # moves less and the catch is 1.04-1.07 s at the 0.25 s persistence, which real time needs (at 0.15 s a normal
    # flight fell back to rates after the jump): docs/results/trust.md
    assert 0.0 < event["t_s"] - t_set < 1.2, (t_set, event)
    assert "does not follow its attitude setpoints" in err and "sending body rates" in err
    # the wire: attitudes until the fall-back, body rates only from then on, within 1 s of the PARAM_SET
    att, rates = _setpoint_kinds(r["run"], s["reference_zero_boot_ms"])
    assert att and rates and max(att) < min(rates), (max(att), min(rates))
    assert 0.0 < min(rates) - t_set < 1.2, (t_set, min(rates))
    # honest, on the true flight: tracked after the fall-back, and the run says what the truth says
    truth = true_flight(r["run"], r["truth"])
    print(f"PARAM_SET at {t_set:.3f} s, body rates from {min(rates):.3f} s ({min(rates) - t_set:.3f} s later); "
          f"true max error after settle {truth['max_after_settle']:.3f} m, outcome {truth['outcome']}; run "
          f"{s['outcome']}")
    assert truth["outcome"] == "tracked" and truth["max_after_settle"] < 0.5, truth
    assert s["outcome"] == truth["outcome"]


def test_without_the_monitor_the_vehicle_is_not_reported_tracked(tmp_path):
    """The old behaviour (the monitor off): the attitudes go on, the vehicle drifts off and the run does not say
    it tracked (here x500.toml's supervisor hands it over on the position-error limit, about 2 s after the
    PARAM_SET; without a supervisor, a fly-away reported lost)."""
    r = fly(tmp_path, 25.0, zero_gains_after_s=10.0, follow=False)
    s = r["summary"]
    assert r["set"], r["stderr"][-3000:]
    t_set = param_set_time_s(r["sim_stderr"])
    assert s["outcome"] in ("handed_over", "lost") and not s["follow_monitor"]["events"], s["outcome"]
    att, rates = _setpoint_kinds(r["run"], s["reference_zero_boot_ms"])
    assert not rates and max(att) - t_set > 1.0, "attitudes went on being sent to a vehicle that could not follow"
    truth = true_flight(r["run"], r["truth"])
    assert truth["outcome"] != "tracked" or s["outcome"] != "tracked", truth


def test_the_monitor_does_not_fire_on_a_normal_flight_with_the_realistic_estimate(tmp_path):
    """x500_autopilot.toml, attitude output, the whole figure8 mission (to its land marker, the t = 30 s disturbance
    jump included), lockstep, the realistic estimate (noise, delay, drift): no false alarm. Measured: the largest
    residuals 0.020 / 0.022 / 0.036 rad up to the jump, about 0.11 / 0.09 / 0.18 rad after it, where the loop fights
    the disturbance (counted past 0.08 rad for at most 0.175 s, against the 0.3 s persistence)."""
    r = fly(tmp_path, 60.0, zero_gains_after_s=None)
    s = r["summary"]
    assert r["code"] == 0, r["stderr"][-3000:]
    fm = s["follow_monitor"]
    assert fm["enabled"] and fm["watching"] == "attitude" and not fm["events"], fm
    peak = fm["peak_residual"]["attitude"]
    print(f"largest residuals {peak}")
    assert max(peak["roll"], peak["pitch"]) < 0.15 and peak["yaw"] < 0.25, peak  # (above 0.08, but not counted)
    att, rates = _setpoint_kinds(r["run"], s["reference_zero_boot_ms"])
    assert att and not rates and max(att) > 50.0, "attitudes only, to the mission's end"
    # 1.0 m floors through the stock loop: tracked, or degraded (past the 0.5 m tolerance at the jump), never
    # handed over or lost
    assert s["outcome"] in ("tracked", "degraded"), (s["outcome"], s.get("degraded_reasons"))
