"""The valid range of every parameter simbridge knows (an unsigned PARAM_SET of MC_ROLLRATE_MAX = -1.8
used to be taken).

A value outside its range, or not finite, is refused: PARAM_VALUE answers the unchanged value (as a real autopilot
answers a PARAM_SET it does not apply), the refusal is counted (``params_rejected``) and said (STATUSTEXT warning).
``--param`` at start is held to the same ranges (a one-line error).

Ranges marked (PX4) / (AP) are the ``@min``/``@max`` (PX4 parameter metadata) or ``@Range`` (ArduPilot) of the
autopilots' parameter docs. Both autopilots publish these for ground stations and do not enforce all of them on
PARAM_SET; simbridge does, since a value outside them is nonsense for its plant. OURS marks simbridge's own range,
where the parameter is ours or our default lies outside the autopilot's range (our stiff inner-loop gains, see
``simbridge.inner_loop``), with the reason.
"""

from __future__ import annotations

import math

__all__ = ["PARAM_RANGES", "param_problem"]

# OURS: rate-loop bandwidth K (rad/s) of alpha = K (omega_sp - omega), discretised at the 1 ms plant step: K dt < 2 is
# needed for stability, and 1000 leaves a factor of two
RATE_BW = (1.0, 1000.0)
# OURS: attitude P (1/s): >= 0 (negative is unstable); up to 200, above our stiff default of 60
ATT_P = (0.0, 200.0)
# OURS: body-rate limits (deg/s) > 0: 0 would pin the rate set point at zero (the vehicle could not turn)
RATE_MAX_PX4 = (1.0, 1800.0)  # (PX4: MC_*RATE_MAX 0 .. 1800)
RATE_MAX_AP = (1.0, 1080.0)  # (AP: ATC_RATE_*_MAX 0 .. 1080, where 0 means no limit)

# The stock profile's parameters. PX4: the @min/@max of mc_rate_control_params.yaml and mc_att_control_params.yaml
# (a missing @max is OURS: 10 for an I gain, 0.1 for a D gain, 1 for a feed-forward and an integrator limit, since
# the output is a normalised torque of at most 1). ArduCopter: OURS throughout (ranges that hold the defaults and
# refuse nonsense; the @Range of ArduPilot's parameter docs were not read).
PX4_STOCK_RANGES = {
    "MC_YAW_WEIGHT": (0.0, 1.0), "MC_YAW_TQ_CUTOFF": (0.0, 10.0),
    "IMU_DGYRO_CUTOFF": (0.0, 500.0),  # OURS: Hz, below the 1 kHz loop's Nyquist; 0 disables
    "MC_ROLLRATE_P": (0.01, 0.5), "MC_PITCHRATE_P": (0.01, 0.6), "MC_YAWRATE_P": (0.0, 0.6),
    "MC_ROLLRATE_D": (0.0, 0.01), "MC_PITCHRATE_D": (0.0, 0.1), "MC_YAWRATE_D": (0.0, 0.1),
    **{f"MC_{a}RATE_I": (0.0, 10.0) for a in ("ROLL", "PITCH", "YAW")},
    **{f"MC_{a}RATE_FF": (0.0, 1.0) for a in ("ROLL", "PITCH", "YAW")},
    **{f"MC_{a}RATE_K": (0.01, 5.0) for a in ("ROLL", "PITCH", "YAW")},
    **{f"MC_{a}_INT_LIM": (0.0, 1.0) for a in ("RR", "PR", "YR")},
}
AP_STOCK_RANGES = {
    **{f"ATC_RAT_{a}_{k}": r for a in ("RLL", "PIT", "YAW") for k, r in (
        ("P", (0.0, 2.5)), ("I", (0.0, 2.5)), ("D", (0.0, 0.1)), ("FF", (0.0, 1.0)), ("IMAX", (0.0, 1.0)),
        ("FLTT", (0.0, 500.0)), ("FLTE", (0.0, 500.0)), ("FLTD", (0.0, 500.0)))},
    "ATC_ACCEL_R_MAX": (0.0, 500000.0), "ATC_ACCEL_P_MAX": (0.0, 500000.0), "ATC_ACCEL_Y_MAX": (0.0, 200000.0),
    "ATC_INPUT_TC": (0.0, 1.0),  # s; 0 = no shaping
}

PARAM_RANGES = {
    "px4": {
        "COM_OF_LOSS_T": (0.0, 60.0),        # (PX4) s
        "COM_DISARM_PRFLT": (-1.0, 600.0),   # OURS: s, <= 0 disables (PX4 gives no bounds)
        "COM_DISARM_LAND": (-1.0, 600.0),    # OURS: s, <= 0 disables (PX4 gives no bounds)
        "MIS_TAKEOFF_ALT": (0.0, 80.0),      # (PX4) m
        "MPC_LAND_SPEED": (0.1, 5.0),        # OURS: m/s, > 0 (PX4: 0.6 up to MPC_Z_VEL_MAX_DN)
        "MC_ROLL_P": ATT_P,                  # (PX4: 0 .. 12; OURS above, our default is 60)
        "MC_PITCH_P": ATT_P,                 # (PX4: 0 .. 12)
        "MC_YAW_P": ATT_P,                   # (PX4: 0 .. 5)
        "SIM_RATE_BW_RP": RATE_BW,           # OURS
        "SIM_RATE_BW_Y": RATE_BW,            # OURS
        "MC_ROLLRATE_MAX": RATE_MAX_PX4,
        "MC_PITCHRATE_MAX": RATE_MAX_PX4,
        "MC_YAWRATE_MAX": RATE_MAX_PX4,
        **PX4_STOCK_RANGES,
    },
    "ardupilot": {
        "GUID_OPTIONS": (0.0, 255.0),        # (AP) bitmask, bits 0..7
        "GUID_TIMEOUT": (0.1, 5.0),          # (AP) s
        "WPNAV_SPEED_UP": (10.0, 1000.0),    # (AP) cm/s
        "WPNAV_SPEED_DN": (10.0, 500.0),     # (AP) cm/s
        "LAND_SPEED": (30.0, 200.0),         # (AP) cm/s
        "DISARM_DELAY": (0.0, 127.0),        # (AP) s
        "ATC_ANG_RLL_P": ATT_P,              # (AP: 3 .. 12; OURS above, our default is 60)
        "ATC_ANG_PIT_P": ATT_P,              # (AP: 3 .. 12)
        "ATC_ANG_YAW_P": ATT_P,              # (AP: 3 .. 12)
        "SIM_RATE_BW_RP": RATE_BW,           # OURS
        "SIM_RATE_BW_Y": RATE_BW,            # OURS
        "ATC_RATE_R_MAX": RATE_MAX_AP,
        "ATC_RATE_P_MAX": RATE_MAX_AP,
        "ATC_RATE_Y_MAX": RATE_MAX_AP,
        **AP_STOCK_RANGES,
    },
}


def param_problem(personality: str, name: str, value: float) -> str | None:
    """Why ``value`` is not a valid ``name`` (None if it is). A parameter without a range must be finite."""
    if not math.isfinite(value):
        return f"{name}={value} not finite"
    lo, hi = PARAM_RANGES.get(personality, {}).get(name, (-math.inf, math.inf))
    if not lo <= value <= hi:
        return f"{name}={value:g} not in {lo:g}..{hi:g}"
    return None
