"""The checks across the keys of a loaded config (:mod:`offboard.config` runs them): each a (holds, message) pair,
the message naming its section in brackets so a failed one can be blamed on the ``--set`` that broke it."""

from __future__ import annotations

import numpy as np

__all__ = ["gain_checks", "range_checks", "flight_checks"]


def range_checks(cfg, sections: dict[str, type]) -> list[tuple[bool, str]]:
    """Every value of a section with ``_ranges`` (config_schema) within its (min, max)."""
    checks = []
    for name, cls in sections.items():
        ranges = getattr(cls, "_ranges", None)
        if not ranges:
            continue
        section = getattr(cfg, name)
        for key, (lo, hi) in ranges.items():
            v = getattr(section, key)
            checks.append((bool(lo <= v <= hi), f"[{name}] {key} must be in [{lo:g}, {hi:g}] (got {v!r})"))
    return checks


# gains, rates and widths that must be > 0 (issue 10: a negative or zero gain is refused, not flown), by section;
# (name, lo, hi): an exponent in the open interval (lo, hi)
_POSITIVE = {
    "controller": ("kp1", "kp2", "kp3", "kp4", "ka1", "ka2", "ka3", "ka4", "min_vertical_accel_m_s2"),
    "envelope": ("gamma_1_s", "k1", "k2", "ks1", "ks2", "beta_lower", "beta_upper", "excess_cap"),
    "filter": ("p1", "p2", "attitude_reference_time_constant_s"),
    "ssnn": ("width", "kw1", "kw2", "kw3", "kw4", "kmu1", "kmu2", "upsilon1", "upsilon2", "kp5", "kp6", "ka5", "ka6",
             "decay_nu", "delete_index_threshold"),
    "ftdo": ("lambda1_p", "lambda2_p", "lambda3_p", "lambda1_a", "lambda2_a", "lambda3_a", "L1", "L2", "kt1", "kt2",
             "kt3", "kt4", "alpha_p", "beta_p", "alpha_a", "beta_a", "reference_differentiator_rad_s"),
}
_NON_NEGATIVE = {"filter": ("sigma", "eta0", "linear_zone"),
                 "controller": ("linear_zone", "observer_bandwidth_rad_s", "observer_lead_s")}
_EXPONENTS = {"controller": (("q1", 0, 1), ("q2", 1, np.inf), ("q3", 0, 1), ("q4", 1, np.inf)),
              "ssnn": (("q5", 0, 1), ("q6", 1, np.inf))}


def gain_checks(cfg) -> list[tuple[bool, str]]:
    """The gains, rates and widths of the controller sections within their signs and intervals."""
    checks = []
    for section, names in _POSITIVE.items():
        obj = getattr(cfg, section)
        checks += [(bool(np.all(np.asarray(getattr(obj, n)) > 0)), f"[{section}] {n} must be > 0") for n in names]
    for section, names in _NON_NEGATIVE.items():
        obj = getattr(cfg, section)
        checks += [(bool(np.all(np.asarray(getattr(obj, n)) >= 0)), f"[{section}] {n} must be >= 0") for n in names]
    for section, rows in _EXPONENTS.items():
        obj = getattr(cfg, section)
        checks += [(lo < getattr(obj, n) < hi, f"[{section}] {n} must be in ({lo:g}, {hi:g})") for n, lo, hi in rows]
    return checks


def flight_checks(cfg) -> list[tuple[bool, str]]:
    """The supervisor, the follow monitor, the Simplex switch, the setpoint limits and the service's clocks."""
    o = cfg.outcome
    checks = []
    su = cfg.supervisor
    checks += [
        (0.0 < su.reopen_fraction < su.recover_ratio < 1.0,
         "[supervisor] needs 0 < reopen_fraction < recover_ratio < 1"),
        (su.saturation_s > 0 and su.max_position_error_m > 0 and su.arm_after_s >= 0
         and su.startup_max_position_error_m >= su.max_position_error_m,
         "[supervisor] needs saturation_s > 0, max_position_error_m > 0, arm_after_s >= 0 and "
         "startup_max_position_error_m >= max_position_error_m"),
        (0.0 < su.max_tilt_rad < np.pi and su.geofence_margin_m >= 0,
         "[supervisor] needs 0 < max_tilt_rad < pi and geofence_margin_m >= 0"),
    ]
    fo = cfg.follow
    checks.append((all(float(x) > 0 for v in (fo.attitude_time_constant_s, fo.rate_time_constant_s,
                                              fo.attitude_tolerance_rad, fo.rate_tolerance_rad_s) for x in v)
                   and fo.persistence_s > 0 and fo.leak_s > 0 and fo.arm_after_s >= 0 and fo.effort_fraction >= 0,
                   "[follow] needs positive time constants, tolerances, persistence_s and leak_s, arm_after_s >= 0 "
                   "and effort_fraction >= 0"))
    en = cfg.envelope
    checks.append((en.contain_ratio == 0.0 or en.contain_fraction < en.contain_ratio,
                   "[envelope] needs contain_fraction < contain_ratio (or contain_ratio = 0, off): a containment "
                   "must leave the error inside the ratio it acts at"))
    sx = cfg.simplex
    checks += [
        (sx.safety_controller in ("px4-pos", "ft-do"), "[simplex] safety_controller must be \"px4-pos\" or \"ft-do\""),
        (sx.horizon_s >= 0 and sx.duty_window_s > 0 and 0 < sx.min_margin < 1 and 0 < sx.max_saturation_duty <= 1,
         "[simplex] needs horizon_s >= 0, duty_window_s > 0, 0 < min_margin < 1, 0 < max_saturation_duty <= 1"),
        (0 < sx.back_tilt_rad < sx.max_tilt_rad < np.pi and 0 < sx.back_tilt_rate_rad_s < sx.max_tilt_rate_rad_s
         and 0 < sx.back_error_m < sx.max_error_m <= sx.startup_max_error_m,
         "[simplex] each back_* threshold must be > 0 and below its max_* (and max_error_m <= startup_max_error_m)"),
        (sx.min_dwell_s >= 0 and sx.back_hold_s >= 0 and sx.arm_after_s >= 0 and sx.max_error_growth_m_s > 0
         and sx.growth_floor_m >= 0 and 0 < sx.reopen_fraction < 1,
         "[simplex] needs min_dwell_s, back_hold_s, arm_after_s, growth_floor_m >= 0, max_error_growth_m_s > 0 and "
         "0 < reopen_fraction < 1"),
        (0 <= sx.safety_observer_bandwidth_rad_s <= 100,
         "[simplex] safety_observer_bandwidth_rad_s must be in [0, 100] rad/s (0: off)"),
        (o.tracked_max_error_m > 0, "[outcome] needs tracked_max_error_m > 0"),
    ]
    sp = cfg.setpoint
    checks.append((sp.thrust_min < sp.thrust_max, "[setpoint] needs thrust_min < thrust_max"))
    sv = cfg.service
    for name in ("connect_timeout_s", "sim_start_timeout_s", "heartbeat_timeout_s", "state_timeout_s",
                 "state_rate_hz", "telemetry_rate_hz", "reentry_timeout_s", "land_timeout_s", "command_ack_timeout_s",
                 "min_state_rate_hz", "ready_timeout_s", "arm_timeout_s"):
        checks.append((getattr(sv, name) > 0, f"[service] {name} must be > 0"))
    checks.append((0.1 <= sv.guided_timeout_s <= 5.0, "[service] guided_timeout_s must be within 0.1 .. 5 s "
                   "(ArduCopter's GUID_TIMEOUT range)"))
    checks.append((sv.prestream_s >= 0, "[service] prestream_s must be >= 0"))
    checks.append((0 <= sv.reentry_hold_s <= 60, "[service] reentry_hold_s must be within 0 .. 60 s"))
    checks.append((0 <= sv.lockstep_spin_us <= 100_000, "[service] lockstep_spin_us must be within 0 .. 100000 us"))
    checks.append((sv.tlog_max_mb >= 0, "[service] tlog_max_mb must be >= 0 (0: no cap)"))
    checks.append((sv.mode_retries >= 1, "[service] mode_retries must be >= 1"))
    checks.append((sv.latency_max_ms > 0 and sv.latency_window_s > 0,
                   "[service] latency_max_ms and latency_window_s must be > 0"))
    checks.append((sv.latency_residual_s >= 0 and sv.timesync_rate_hz >= 0,
                   "[service] latency_residual_s and timesync_rate_hz must be >= 0 (0: none)"))
    checks.append((bool(sv.zenoh_prefix) and "/" not in sv.zenoh_prefix and "*" not in sv.zenoh_prefix,
                   "[service] zenoh_prefix must be one key chunk (no '/' or '*')"))
    return checks
