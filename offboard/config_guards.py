"""The sections of the configuration that guard a flight: the supervisor, the follow monitor, the Simplex switch
and the setpoint limits. Typed, frozen dataclasses as in :mod:`offboard.config_schema` (its conventions: units in
the names, ``_lengths``, ``_choices``, ``_ranges``); :mod:`offboard.config` loads and checks them (and re-exports
them)."""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass

from .config_schema import Vec, frozen_vec

__all__ = ["SupervisorConfig", "FollowConfig", "SimplexConfig", "SetpointConfig", "TuningConfig", "FOLLOW_FALLBACKS"]


@dataclass(frozen=True)
class SupervisorConfig:
    """Graceful degradation (OURS: the paper has none; ``offboard.supervisor``, docs/results/stress.md "Graceful degradation"):
    envelope recovery and hand-over to the autopilot. Optional; off by default, so a file turns it on with one
    line (``enabled = true``) and the paper's numbers do not move."""

    enabled: bool = False
    recover_ratio: float = 0.95  # |e| / rho on an axis above this re-opens that axis' envelope
    reopen_fraction: float = 0.25  # the re-opened envelope puts |e| at this fraction of rho (eps = tan(pi/8))
    saturation_s: float = 0.5  # a channel saturated this long without a break re-opens the axes it drives
    max_position_error_m: float = 1.5  # hand over at this position error (< lost 2 m)
    # the limit applies in full from here; before, over the second half of the start-up, with an allowance on top
    # (offboard.control.startup_allowance)
    arm_after_s: float = 10.0
    # before arm_after_s the limit (allowance included, and in the start-up's first half) is never above this (m)
    startup_max_position_error_m: float = 3.0
    max_tilt_rad: float = 1.5707963267948966  # hand over above this tilt (90 deg: the thrust holds no height)
    geofence_margin_m: float = 0.0  # hand over this far outside the [limits] geofence


FOLLOW_FALLBACKS = ("rates", "handover")


@dataclass(frozen=True)
class FollowConfig:
    """The follow monitor (OURS, issue 23; ``offboard.control.follow``, docs/results/trust.md): does the vehicle follow the
    attitudes (``--output attitude``) or body rates (``rates``) it is sent, on its inner loop's first-order
    response? Optional; off by default (the paper's frame flies torques). When it stops following: ``fallback =
    "rates"`` sends body rates from then on (they bypass the attitude P gains), watched in turn on the rate loop's
    response, and hands over (the autopilot's hold) if those are not followed either; ``"handover"`` hands over at
    once."""

    enabled: bool = False
    attitude_time_constant_s: Vec = dataclasses.field(default_factory=lambda: frozen_vec(0.25, 0.25, 0.357))
    rate_time_constant_s: Vec = dataclasses.field(default_factory=lambda: frozen_vec(0.04, 0.04, 0.4))
    attitude_tolerance_rad: Vec = dataclasses.field(default_factory=lambda: frozen_vec(0.08, 0.08, 0.3))
    rate_tolerance_rad_s: Vec = dataclasses.field(default_factory=lambda: frozen_vec(5.0, 5.0, 5.0))
    persistence_s: float = 0.3  # |residual| above the tolerance this long without a break: not following
    leak_s: float = 1.0  # the model's pull towards the measurement (its own error does not accumulate)
    # watching attitudes, an axis counts only while the vehicle turns towards its setpoint at less than this share of
    # the loop's own rate |u - y| / tau (a disturbance is fought, a zeroed gain is not)
    effort_fraction: float = 0.1
    arm_after_s: float = 2.0  # nothing judged this long after offboard entry (or re-entry, or the fallback)
    fallback: str = "rates"
    _lengths: typing.ClassVar = {"attitude_time_constant_s": 3, "rate_time_constant_s": 3,
                                 "attitude_tolerance_rad": 3, "rate_tolerance_rad_s": 3}
    _choices: typing.ClassVar = {"fallback": FOLLOW_FALLBACKS}


@dataclass(frozen=True)
class SimplexConfig:
    """The Simplex switch (issue 21; OURS, after Sha, "Using simplicity to control complexity", IEEE Software 2001;
    ``offboard.control.simplex``): a safety controller takes the vehicle from SSNN-APPC (and its ablations) while
    recovery is still easy, and gives it back once the state has sat in the recovery region. Optional; off by
    default (paper.toml's numbers do not move). Every threshold is ours: configs/paper.toml says why each value."""

    enabled: bool = False
    safety_controller: str = "px4-pos"
    # which recoverability reasons switch (offboard.control.simplex FLIGHT_REASONS): "flight", the true flight
    # leaving the path (error, error growth, predicted error); "all", those and the APPC's own state (margin,
    # saturation, tilt, tilt rate, predicted tilt), which only the paper's envelope law without the containment needs
    triggers: str = "flight"
    horizon_s: float = 0.2  # the plant-model prediction's horizon
    min_margin: float = 0.15  # switch when 1 - |e_i|/rho_i falls below this on any axis
    duty_window_s: float = 0.5  # the saturation duty's time constant
    max_saturation_duty: float = 0.9  # switch above this fraction of recent steps with a channel saturated
    max_tilt_rad: float = 1.0  # switch above this measured tilt
    max_predicted_tilt_rad: float = 1.45  # switch above this tilt predicted horizon_s ahead
    # the tilt and predicted-tilt tests switch only once they have held this long without a break (s; PX4's failure
    # detector's FD_FAIL_R_TTRI / FD_FAIL_P_TTRI as the model): one noisy step's prediction does not switch
    tilt_trigger_s: float = 0.1
    max_tilt_rate_rad_s: float = 8.0  # switch above this tilt rate (|d phi/dt|, |d theta/dt|)
    max_error_m: float = 1.2  # switch above this position error, measured or predicted (+ the start-up allowance)
    startup_max_error_m: float = 2.4  # before arm_after_s that limit (allowance included) is never above this (m)
    max_error_growth_m_s: float = 2.0  # switch when the error grows faster than this while above growth_floor_m
    growth_floor_m: float = 0.3
    arm_after_s: float = 10.0  # the error tests apply in full from here, the growth test starts here
    min_dwell_s: float = 1.0  # the safety controller flies at least this long
    back_error_m: float = 0.8  # back to SSNN-APPC once error, tilt and tilt rate sit below these ...
    back_tilt_rad: float = 0.4
    back_tilt_rate_rad_s: float = 1.0
    back_hold_s: float = 1.0  # ... for this long without a break
    reopen_fraction: float = 0.25  # at the switch back each envelope puts |e_i| at this fraction of rho_i
    # at the switch back the attitude envelopes restart from at least this rho (rad): the APPC's attitude error is
    # against its own Theta_d, which px4-pos never computed, so no measured error can size them
    back_attitude_rho_rad: float = 4.0
    # the safety controller's position and velocity gains (MPC_XY_P, MPC_Z_P, MPC_XY_VEL_P_ACC, MPC_XY_VEL_I_ACC,
    # MPC_Z_VEL_I_ACC): PX4's stock values by default, as a user tunes them per airframe
    safety_xy_p: float = 0.95
    safety_z_p: float = 1.0
    safety_xy_vel_p: float = 1.8
    safety_xy_vel_i: float = 0.4
    safety_z_vel_i: float = 2.0
    # the safety controller's disturbance observer (control/accel_observer.py, run on every step so that it has
    # converged when the safety controller takes over), its estimate subtracted from the reference acceleration the
    # safety controller is given (rad/s; 0: off, PX4's stock loop alone; px4-pos only, ft-do has its own; paper.toml
    # says why it is off)
    safety_observer_bandwidth_rad_s: float = 0.0
    _choices: typing.ClassVar = {"triggers": ("flight", "all")}


@dataclass(frozen=True)
class SetpointConfig:
    """What the service asks of the autopilot's attitude loop (issue 20; OURS to have it, the values PX4's): the
    limits PX4's position controller keeps on its own attitude setpoints (``offboard.control.limits``), the body-rate
    feed-forward of the ``attitude`` output, and the hover thrust learned in flight (``offboard.control.hover``).
    Optional; every switch off by default, so the paper's run does not move (paper.toml has no [setpoint]); the
    airframe files turn them on. ``_ranges``: (min, max) of each value, PX4's @min/@max where it has them; the unit
    is in the name (normalised thrust: of the model's thrust_max_N)."""

    # the limits (offboard/control/limits.py): on the thrust vector of (38) in the cascade (so simulate flies them
    # too) and on every attitude / rates setpoint the service encodes
    limits: bool = False
    tilt_max_rad: float = 0.7853981633974483  # MPC_TILTMAX_AIR 45 deg (multicopter_position_control_limits_params)
    thrust_min: float = 0.12  # MPC_THR_MIN (same file)
    thrust_max: float = 1.0  # MPC_THR_MAX (same file)
    thrust_xy_margin: float = 0.3  # MPC_THR_XY_MARG (multicopter_position_control_params.yaml)
    roll_rate_max_rad_s: float = 3.839724354387525  # MC_ROLLRATE_MAX 220 deg/s (mc_att_control_params)
    pitch_rate_max_rad_s: float = 3.839724354387525  # MC_PITCHRATE_MAX 220 deg/s
    yaw_rate_max_rad_s: float = 1.0471975511965976  # MPC_YAWRAUTO_MAX 60 deg/s (multicopter_autonomous_params)
    # the attitude output's SET_ATTITUDE_TARGET carries the body rates of the path of Theta_d (type_mask 0) as
    # feed-forward; off: attitude + thrust only (type_mask 7), as before
    feedforward: bool = False
    # a lead on Theta_d for the attitude output (OURS): the attitude sent is Theta_d + lead d hat Theta_d/dt (roll
    # and pitch), which cancels a first-order attitude response of that time constant (PX4: ~1 / MC_ROLL_P); 0: none
    attitude_lead_s: float = 0.0
    # the hover thrust learned in flight (offboard/control/hover.py, after PX4's mc_hover_thrust_estimator)
    hover_thrust_estimator: bool = False
    hover_thrust_noise: float = 0.0036  # HTE_HT_NOISE: the process noise of the hover thrust (normalised / s)
    hover_thrust_err_init: float = 0.1  # HTE_HT_ERR_INIT: the initial std of the hover thrust (normalised)
    _ranges: typing.ClassVar = {"tilt_max_rad": (0.3490658503988659, 1.5533430342749532),  # 20..89 deg
                                "thrust_min": (0.05, 0.5), "thrust_max": (0.1, 1.0), "thrust_xy_margin": (0.0, 0.5),
                                "roll_rate_max_rad_s": (0.0, 31.41592653589793),  # 0..1800 deg/s
                                "pitch_rate_max_rad_s": (0.0, 31.41592653589793),
                                "yaw_rate_max_rad_s": (0.08726646259971647, 6.283185307179586),  # 5..360 deg/s
                                "hover_thrust_noise": (0.0001, 1.0),
                                "hover_thrust_err_init": (0.0, 0.5), "attitude_lead_s": (0.0, 1.0)}


@dataclass(frozen=True)
class TuningConfig:
    """The outer loop set from the inner loop it flies through (``offboard/control/inner_loop_fit.py``; OURS: the
    paper flies no autopilot). With ``auto``, the ``attitude`` output identifies the autopilot's attitude response
    (commanded against measured roll and pitch, a first-order lag with a dead time) from the flight itself, no
    extra manoeuvre, and sets the lead on Theta_d ([setpoint] attitude_lead_s) from it: the first fit at take-off,
    then refitted every ``refit_s``. Optional; off by default, so a file that does not turn it on flies as before."""

    auto: bool = False
    sample_s: float = 0.01  # one sample every this long (the estimate comes at 200 Hz; 100 Hz is plenty for a ~0.3 s lag)
    window_s: float = 4.0  # the samples fitted: the last this long (figure8's ~6 s turn, most of it)
    first_fit_s: float = 4.0  # no lead is changed before this much flight (the window must be full)
    refit_s: float = 2.0  # refitted this often after that (0: the first fit only)
    max_delay_s: float = 0.6  # equivalent lags scanned 0..this
    prefilter_hz: float = 1.5  # u and y low-passed alike here before the fit (the outer loop's band: figure8 < 0.5 Hz)
    min_excitation_rad: float = 0.02  # a window whose commanded attitude moves less (std) is not fitted
    min_r2: float = 0.9  # a fit that explains less of the measured attitude's variance is not used
    lead_max_s: float = 0.6  # the lead never beyond this
    # the lead is the median of the last this many fits' (1: the last fit's). 5 (10 s at refit_s 2): after the
    # t = 30 s jump of (65) single windows fitted 0.10-0.13 s against 0.19-0.22 s before it (x500, PX4 stock)
    lead_median_of: int = 5
    delay_share: float = 1.0  # the lead is the fitted T + this share of the fitted lag (fit_delay: T is 0)
    # the position floors rho_inf ([envelope]) raised with the fitted lag: the file's times max(1, lag /
    # floors_reference_lag_s), never lowered in a flight, at most floors_max_m; 0: the file's floors stand
    floors_reference_lag_s: float = 0.0
    floors_max_m: float = 1.5
    _ranges: typing.ClassVar = {"sample_s": (0.001, 0.1), "window_s": (0.5, 30.0), "first_fit_s": (0.5, 60.0),
                                "refit_s": (0.0, 60.0), "max_delay_s": (0.0, 1.0), "prefilter_hz": (0.1, 20.0), "min_excitation_rad": (0.0, 1.0),
                                "min_r2": (0.0, 1.0), "lead_max_s": (0.0, 1.0), "delay_share": (0.0, 2.0),
                                "lead_median_of": (1, 100),
                                "floors_reference_lag_s": (0.0, 2.0), "floors_max_m": (0.01, 10.0)}
