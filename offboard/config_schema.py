"""The sections of the configuration: one typed, frozen dataclass per TOML section (``configs/paper.toml``).

Units are in the key names (SI, angles in radians); per-axis lists are read-only ``numpy`` float arrays whose
lengths are the ``_lengths`` of each class, and ``_choices`` lists the words a string key may take. A field with a
default may be left out of a file. The sections that guard a flight are in :mod:`offboard.config_guards`. :mod:`offboard.config` loads, composes and checks them (and re-exports them).
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass

import numpy as np

__all__ = ["Vec", "ModelParams", "ScenarioParams", "DisturbanceConfig", "NoiseConfig", "EstimatorConfig", "ReadingsConfig",
           "OutcomeConfig", "AirframeConfig", "EnvelopeConfig", "FilterConfig", "ControllerGains", "SSNNConfig",
           "FTDOConfig", "ServiceConfig", "SimbridgeConfig", "ROTOR_LAYOUTS",
           "INNER_LOOP_PROFILES",
           "DISTURBANCE_KINDS", "FTDO_OBSERVER_FORMS", "CENTRE_LAYOUTS", "LATENCY_COMPENSATIONS", "LOCKSTEP_CPUS",
           "ARDUPILOT_HOLDS", "frozen_vec"]

Vec = np.ndarray  # a per-axis float array; its length is given by the ``_lengths`` of each dataclass
ROTOR_LAYOUTS = ("none", "x", "plus")
INNER_LOOP_PROFILES = ("stiff", "stock")
OUTPUTS = ("torque", "attitude", "rates")  # [scenario] output (the service's OutputMode values)
PERSONALITIES = ("px4", "ardupilot")  # [simbridge] personality (simbridge.options.PERSONALITIES)
NOISE_PROFILES = ("none", "realistic")  # configs/noise/<name>.toml ("none": no file)


def frozen_vec(*values: float) -> Vec:
    arr = np.asarray(values, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class ModelParams:
    """Quadrotor model of eq. (1)-(4) (paper, Section IV)."""

    mass_kg: float
    arm_length_m: float
    inertia_kg_m2: Vec  # [Jx, Jy, Jz]
    gravity_m_s2: float
    thrust_coeff_b: float
    yaw_coeff_c: float
    drag_position_K_N_s_m: Vec  # K_p = [Kx, Ky, Kz]
    drag_attitude_K_N_m_s: Vec  # K_a = [Kphi, Ktheta, Kpsi]
    rotor_inertia_kg_m2: float  # J_r
    thrust_max_N: float  # tau_f,max of (4)
    torque_max_N_m: Vec  # tau_max of (4), [phi, theta, psi]
    # OURS (the paper's plant has none): a first-order lag of the actuators, on the saturated thrust and torques
    # alike; 0 = none, the paper's plant. An airframe file sets its motors' time constant. The controllers ignore it.
    motor_time_constant_s: float = 0.0
    # OURS (the paper's plant has none): the rotors behind (4) (``offboard.model.rotors``). "none" = the paper's box
    # (4) on the four channels. "x" / "plus": the demand is allocated to four rotors of thrust_max_N / 4 each (lever
    # arm_length_m, yaw moment yaw_coeff_c / thrust_coeff_b N m per N), each rotor saturates (torque authority
    # shrinks near full thrust and near idle), motor_time_constant_s lags each rotor's command, and the rotor's
    # thrust is rotor_thrust_curve [c0, c1, c2] of its command u in [0, 1] (T / T_max = c0 + c1 u + c2 u^2, summing
    # to 1), which the mixer linearises with thrust_model_factor f (PX4 THR_MDL_FAC, ArduCopter MOT_THST_EXPO: it
    # assumes T / T_max = (1 - f) u + f u^2).
    rotor_layout: str = "none"
    rotor_thrust_curve: Vec = dataclasses.field(default_factory=lambda: frozen_vec(0.0, 1.0, 0.0))
    thrust_model_factor: float = 0.0
    _lengths: typing.ClassVar = {"inertia_kg_m2": 3, "drag_position_K_N_s_m": 3, "drag_attitude_K_N_m_s": 3,
                                 "torque_max_N_m": 3, "rotor_thrust_curve": 3}
    _choices: typing.ClassVar = {"rotor_layout": ROTOR_LAYOUTS}


@dataclass(frozen=True)
class ScenarioParams:
    """The simulation study: duration, step, initial state (Section IV). What pushes the plant is [disturbance]."""

    duration_s: float
    dt_s: float
    initial_position_m: Vec
    initial_euler_rad: Vec
    desired_yaw_rad: float
    log_decimation: int
    mission: str = "paper"  # what `simulate`, `compare` and the service fly without --mission (offboard.mission)
    # what the offline loop sends the vehicle (the service's --output): "torque" (the paper's plant inputs), or
    # "attitude" / "rates" (the service's setpoints, flown through [simbridge] inner_loop of [simbridge] personality)
    output: str = "torque"
    _lengths: typing.ClassVar = {"initial_position_m": 3, "initial_euler_rad": 3}
    _choices: typing.ClassVar = {"output": OUTPUTS}


DISTURBANCE_KINDS = ("paper", "none", "gust")
FTDO_OBSERVER_FORMS = ("textbook", "printed")
CENTRE_LAYOUTS = ("diagonal", "lattice", "random")
LATENCY_COMPENSATIONS = ("predict", "off")
LOCKSTEP_CPUS = ("shared", "any", "split")  # [service] lockstep_cpu (offboard/service/affinity.py)
ARDUPILOT_HOLDS = ("brake", "loiter")  # [service] ardupilot_hold: ArduCopter's hand-back hold (service/dialects.py)


@dataclass(frozen=True)
class DisturbanceConfig:
    """What pushes the plant (1): ``paper`` = eq. (65), ``none``, or ``gust`` (OURS: steady wind plus 1-cosine gusts,
    seeded). ``scale`` multiplies the whole d = [d_v (m/s^2), d_omega (rad/s^2)], ``channel_scale`` each of its six
    channels [x, y, z, phi, theta, psi] on top (an airframe file uses it to fit (65) to that frame's authority,
    docs/airframes.md section 6). The section is optional."""

    kind: str = "paper"
    scale: float = 1.0
    channel_scale: Vec = dataclasses.field(default_factory=lambda: frozen_vec(1.0, 1.0, 1.0, 1.0, 1.0, 1.0))
    jump_s: float = 30.0  # (65) mutates at this time (kind "paper" only)
    jump_scale: float = 1.0  # OURS: an extra factor on (65) after jump_s (a forced loss mid-flight, e.g. 5)
    wind_m_s2: Vec = dataclasses.field(default_factory=lambda: frozen_vec(0.5, 0.0, 0.0))  # gust: steady part of d_v
    gust_peak_m_s2: float = 1.0  # gust: peak of one gust's d_v (a random direction)
    gust_peak_rad_s2: float = 0.0  # gust: peak of one gust's d_omega (random signs per axis)
    gust_period_s: float = 5.0  # gust: one gust starts at a random time in each period of this length
    gust_duration_s: float = 2.0  # gust: how long one gust lasts (<= gust_period_s)
    seed: int = 0  # gust: the same seed gives the same gusts
    # OURS (issue 21's stresses, offline only): a force step added to any kind (a wind step of step_force_N on the
    # plant's mass from step_start_s for step_duration_s), and a thrust dip (the plant can give only
    # thrust_dip_fraction of what is asked from thrust_dip_start_s for thrust_dip_duration_s; 1: no dip)
    step_force_N: Vec = dataclasses.field(default_factory=lambda: frozen_vec(0.0, 0.0, 0.0))
    step_start_s: float = 35.0
    step_duration_s: float = 5.0
    thrust_dip_fraction: float = 1.0
    thrust_dip_start_s: float = 35.0
    thrust_dip_duration_s: float = 0.5
    # OURS: a burst, the whole d (after channel_scale) times burst_scale from burst_start_s for burst_duration_s
    # (1: none): a disturbance x5 mid-flight that a vehicle can live through, then the flight goes on as before
    burst_scale: float = 1.0
    burst_start_s: float = 15.0
    burst_duration_s: float = 1.0
    _lengths: typing.ClassVar = {"wind_m_s2": 3, "channel_scale": 6, "step_force_N": 3}
    _choices: typing.ClassVar = {"kind": DISTURBANCE_KINDS}


@dataclass(frozen=True)
class NoiseConfig:
    """What the controller measures: the estimator error model of ``offboard.model.noise`` (delay, Gauss-Markov
    drift, white noise) and the stream's rate and jitter. SI units, standard deviations; 0 = off. Optional.
    ``profile = "realistic"`` fills every key not written from ``configs/noise/realistic.toml``."""

    profile: str = "none"  # "none": the keys as written (default: the paper's noiseless 1 kHz truth); "realistic"
    position_m: float = 0.0  # white, per axis
    velocity_m_s: float = 0.0
    attitude_rad: float = 0.0  # on each Euler angle
    rate_rad_s: float = 0.0  # on each Euler rate (paper frame; simbridge: its FRD body rates follow from them)
    position_drift_m: float = 0.0  # Gauss-Markov drift, stationary standard deviation per axis
    velocity_drift_m_s: float = 0.0
    drift_time_constant_s: float = 10.0  # its correlation time
    delay_s: float = 0.0  # the estimate is the truth of this long ago (whole plant steps)
    state_rate_hz: float = 0.0  # how often a new estimate comes (0: every plant step, the paper's 1 kHz)
    jitter: float = 0.0  # each gap spread uniformly by +- this fraction of the period (0 <= jitter < 1)
    seed: int = 0  # the same seed gives the same numbers
    _choices: typing.ClassVar = {"profile": NOISE_PROFILES}

    @property
    def enabled(self) -> bool:
        """Any error on the estimate (the rate and jitter are the schedule's, not errors)."""
        return any(v > 0 for v in (self.position_m, self.velocity_m_s, self.attitude_rad, self.rate_rad_s,
                                   self.position_drift_m, self.velocity_drift_m_s, self.delay_s))


@dataclass(frozen=True)
class EstimatorConfig:
    """OURS (noise robustness): a Kalman filter on the measured position and velocity in front of the APPC
    cascade (``offboard/control/estimator.py``). Optional; off by default (the paper's controller sees the state as
    measured). px4-pos and ft-do never use it: they fly the estimate as the autopilot gives it."""

    kind: str = "none"  # "none" or "kalman"
    position_noise_m: float = 0.002  # r_p: the white position noise it expects (standard deviation)
    velocity_noise_m_s: float = 0.01  # r_v
    jerk_intensity: float = 100.0  # q, m^2/s^5: how fast the lumped disturbance d may change
    # OURS (issue 19, the controller at its own rate): > 0 steps the APPC cascade every 1 / fast_step_hz s between
    # estimates, the predictor (offboard/model/predict.py: the model (1)-(4) with the outputs it held) carrying the
    # state from the last estimate; 0 (default): one step per estimate, the output held until the next one
    fast_step_hz: float = 0.0
    # OURS: the age of each estimate (s) the predictor moves it forward by (0: taken as the state of its arrival).
    # With fast_step_hz = 0 and delay_s > 0 each estimate is still predicted forward by its age (delay compensation)
    delay_s: float = 0.0
    # OURS: the time constants (s) over which each estimate's correction of the predicted state is blended in,
    # [p and v, Theta and omega]: a complementary filter of the prediction and the estimate (as PX4 EKF2's output
    # predictor, EKF2_TAU_POS / EKF2_TAU_VEL); 0: the estimate replaces the prediction. Only with the predictor
    blend_s: Vec = dataclasses.field(default_factory=lambda: frozen_vec(0.0, 0.0))
    _lengths: typing.ClassVar = {"blend_s": 2}
    _choices: typing.ClassVar = {"kind": ("none", "kalman")}


@dataclass(frozen=True)
class ReadingsConfig:
    """The readings of the paper that decide outcomes near the saturation limit (docs/design.md §5). Optional;
    the defaults are the readings every figure of docs/results/ was made with."""

    minus_e_term: bool = True  # the "- e" of (26) and (41), before "- lambda e"
    rho_dot_delta_u: bool = True  # the delta_u term of rho_dot, d/dt of k1 (exp(k2 delta_u) - 1) in (18)
    ftdo_observer: str = "textbook"  # (66)-(67): Levant's form, or "printed" (L^(1/3) on every line, |.|^1 last)
    _choices: typing.ClassVar = {"ftdo_observer": FTDO_OBSERVER_FORMS}


@dataclass(frozen=True)
class OutcomeConfig:
    """How a run is judged in summary.json (OURS, the paper has no such test). Optional."""

    lost_threshold_m: float = 2.0  # lost from the first step after settle_s with the position error norm >= this
    settle_s: float = 10.0  # the start-up transient (the envelope has shrunk to ~ rho_inf by then) is judged only by:
    # lost also from the first step before settle_s with the position error norm >= this (the start-up's own bound)
    startup_lost_threshold_m: float = 4.0
    # tracked (issue 21) only if the largest error after settle_s stays below this (else degraded, or lost)
    tracked_max_error_m: float = 0.5


@dataclass(frozen=True)
class LimitsConfig:
    """What a mission may ask of the vehicle (OURS: the paper flies no missions), checked before the flight and on
    every live command (offboard.mission.validate). The geofence is a box relative to the mission origin, paper
    frame, z up; the tilt is what the reference acceleration demands. Optional; the defaults suit the built-in
    missions (the paper's climbs to 30 m and swings 8 m, at up to 3.4 m/s) on a 2 kg quadrotor."""

    geofence_min_m: Vec = dataclasses.field(default_factory=lambda: frozen_vec(-20.0, -20.0, -0.5))
    geofence_max_m: Vec = dataclasses.field(default_factory=lambda: frozen_vec(20.0, 20.0, 35.0))
    max_speed_m_s: float = 5.0
    max_accel_m_s2: float = 5.0
    max_tilt_rad: float = 0.6  # 34 deg
    _lengths: typing.ClassVar = {"geofence_min_m": 3, "geofence_max_m": 3}


@dataclass(frozen=True)
class SimbridgeConfig:
    """What the built-in vehicle's autopilot runs under an ``attitude`` or ``rates`` setpoint (OURS: the paper has
    no autopilot; ``simbridge.inner_loop``, docs/results/stock-loops.md "Stock autopilot dynamics"). Optional. ``inner_loop = "stiff"``:
    the paper frame's profile, an attitude P 60/60/15 and a 200/200/80 rad/s rate loop in angular acceleration,
    which the paper's gains need; ``"stock"``: the personality's stock loop (PX4 MC_* attitude P and rate PID with
    K, or ArduCopter ATC_ANG_* and ATC_RAT_* PIDs) with its default parameters, its output a normalised torque
    that the autopilot's mixer normalisation turns into newton metres. The airframe files choose "stock"."""

    inner_loop: str = "stiff"
    # the personality whose loop the offline loop (``simulate``, ``sweep``) flies under [scenario] output "attitude"
    # or "rates" (simbridge itself takes --personality)
    personality: str = "px4"
    # OURS (issue 20's robustness grid): the stock rate PID times this (PX4 MC_*RATE_K, ArduCopter ATC_RAT_*_P/I/D),
    # in simbridge and offline; 1 = the autopilot's stock gains
    rate_gain_scale: float = 1.0
    _choices: typing.ClassVar = {"inner_loop": INNER_LOOP_PROFILES, "personality": PERSONALITIES}
    _ranges: typing.ClassVar = {"rate_gain_scale": (0.01, 100.0)}


@dataclass(frozen=True)
class AirframeConfig:
    """Which airframe the file describes (summary.json ``airframe``). Optional; the paper's frame by default.

    ``autopilot_overlay``: the file (beside this one) that flies this frame through an autopilot's own inner loop
    (the service's ``attitude`` and ``rates`` outputs). The service takes it for those outputs when given this file,
    and says so; "" (the default, and in the overlay itself) takes the file as it is."""

    name: str = "paper"
    autopilot_overlay: str = ""


@dataclass(frozen=True)
class EnvelopeConfig:
    """Adjustable prescribed performance function, eq. (18)-(25); six axes [x, y, z, phi, theta, psi]."""

    rho0: Vec
    rho_inf: Vec
    gamma_1_s: Vec
    k1: Vec
    k2: Vec
    ks1: float
    ks2: float
    beta_lower: Vec
    beta_upper: Vec
    excess_cap: Vec  # [f, phi, theta, psi], units of each channel
    clamp_fraction: float
    # OURS (issue 21; offboard/control/envelope.py "Containment"): the envelope kept around the error under
    # saturation, not only widened by (19). contain_ratio > 0: an error that reaches this share of its envelope (20)
    # restarts that axis's decay (18) from |e| / contain_fraction in the same step, before (24); 0: off, as printed
    contain_ratio: float = 0.0
    contain_fraction: float = 0.5
    # saturated_floor_m > 0: once the roll or pitch torque has been saturated saturated_floor_after_s in a row, the
    # position envelopes are kept at least this wide (m) while it lasts, then decay by (18) again; 0: off
    saturated_floor_m: float = 0.0
    saturated_floor_after_s: float = 0.02
    _lengths: typing.ClassVar = {"rho0": 6, "rho_inf": 6, "gamma_1_s": 6, "k1": 6, "k2": 6, "beta_lower": 6,
                                 "beta_upper": 6, "excess_cap": 4}
    _ranges: typing.ClassVar = {"contain_ratio": (0.0, 0.99), "contain_fraction": (0.05, 0.95),
                                "saturated_floor_m": (0.0, 10.0), "saturated_floor_after_s": (0.001, 1.0)}


@dataclass(frozen=True)
class FilterConfig:
    """Adaptive fixed-time command filter, eq. (27)-(29); six axes (three position, three attitude filters)."""

    time_constant_s: Vec
    p1: Vec
    p2: Vec
    q_m: float
    q_n: float
    sigma: Vec
    eta0: Vec
    attitude_reference_time_constant_s: Vec
    # OURS (noise robustness, offboard/control/command_filter.py): the linear zone of sig^q_m in (27a), per filter
    # input: [z_p x3 (position filters), Theta_d x3 (attitude reference filters), z_a x3 (attitude filters)], in
    # that input's unit (m/s, rad, rad/s). 0 = none: the paper's filter, which is a one-step differentiator of its
    # input near xi = 0 (sig^q_m's gain is unbounded there).
    linear_zone: Vec = dataclasses.field(default_factory=lambda: frozen_vec(*([0.0] * 9)))
    _lengths: typing.ClassVar = {"time_constant_s": 6, "p1": 6, "p2": 6, "sigma": 6, "eta0": 6,
                                 "attitude_reference_time_constant_s": 3, "linear_zone": 9}


@dataclass(frozen=True)
class ControllerGains:
    """Backstepping gains of (26), (41), (47) and the fixed-time exponents (Table 1)."""

    kp1: Vec
    kp2: Vec
    kp3: Vec
    kp4: Vec
    ka1: Vec
    ka2: Vec
    ka3: Vec
    ka4: Vec
    q1: float
    q2: float
    q3: float
    q4: float
    min_vertical_accel_m_s2: float
    # OURS (noise robustness, numerics.sig_linear_zone): the linear zone of the q < 1 powers, per term:
    # [sig^q1(eps_p) of (26), sig^q3(e_p2) of (47), sig^q1(eps_a) of (41), sig^q3(e_a2) of (47)], in each argument's
    # unit (eps: none; e_p2 m/s; e_a2 rad/s). 0 = none: the paper's powers.
    linear_zone: Vec = dataclasses.field(default_factory=lambda: frozen_vec(0.0, 0.0, 0.0, 0.0))
    # OURS (control/accel_observer.py): the observed translational disturbance fed forward into (47)'s u_p, the
    # observer's bandwidth (rad/s; 0 = off, the paper's) and the lead of its prediction (s, the inner loop's lag)
    observer_bandwidth_rad_s: float = 0.0
    observer_lead_s: float = 0.0
    # OURS (control/limits.py allocate_saturated; docs/results/stress-simplex.md section 10): how a thrust vector
    # of (38) longer than thrust_max is brought within it. "direction": its direction kept and its length clipped
    # by (4), as the paper has it. "px4": PX4's position controller's allocation (MPC_THR_XY_MARG, the horizontal
    # first up to saturation_xy_margin of thrust_max, then the vertical, then the horizontal the rest), on those
    # steps only. [setpoint] limits, where on, take precedence (they limit every step).
    saturation_allocation: str = "direction"
    saturation_xy_margin: float = 0.5  # normalised (of thrust_max), MPC_THR_XY_MARG's range
    _lengths: typing.ClassVar = {**{k: 3 for k in ("kp1", "kp2", "kp3", "kp4", "ka1", "ka2", "ka3", "ka4")},
                                 "linear_zone": 4}
    _choices: typing.ClassVar = {"saturation_allocation": ("direction", "px4")}
    _ranges: typing.ClassVar = {"saturation_xy_margin": (0.0, 0.5)}


@dataclass(frozen=True)
class SSNNConfig:
    """Self-structuring RBF network, eq. (5)-(9), weight law (48), robust term (49)."""

    initial_neurons: int
    centre_min: float
    centre_max: float
    width: float
    split_threshold_G: float
    delete_threshold_P: float
    kw1: float
    kw2: float
    kw3: float
    kw4: float
    kmu1: float
    kmu2: float
    upsilon1: float
    upsilon2: float
    kp5: Vec
    kp6: Vec
    ka5: Vec
    ka6: Vec
    q5: float
    q6: float
    decay_nu: float
    delete_index_threshold: float
    max_neurons: int
    min_neurons: int
    revise_every_steps: int
    max_changes_per_revision: int
    centre_layout: str = "diagonal"  # initial centres (OURS; the paper: "uniformly distributed"), see ssnn.py
    centre_seed: int = 0  # centre_layout "random" only
    _lengths: typing.ClassVar = {"kp5": 3, "kp6": 3, "ka5": 3, "ka6": 3}
    _choices: typing.ClassVar = {"centre_layout": CENTRE_LAYOUTS}


@dataclass(frozen=True)
class FTDOConfig:
    """Finite-time disturbance-observer baseline, eq. (66)-(69), Table 2."""

    lambda1_p: float
    lambda2_p: float
    lambda3_p: float
    lambda1_a: float
    lambda2_a: float
    lambda3_a: float
    L1: float
    L2: float
    kt1: float
    kt2: float
    kt3: float
    kt4: float
    alpha_p: float
    beta_p: float
    alpha_a: float
    beta_a: float
    reference_differentiator_rad_s: float


@dataclass(frozen=True)
class ServiceConfig:
    """The MAVLink service's timeouts and rates (OURS: the paper has no service). The section is optional."""

    connect_timeout_s: float = 20.0  # wait this long for the vehicle's first HEARTBEAT
    sim_start_timeout_s: float = 600.0  # --sim: wait this long for the built-in vehicle to start (its compile)
    heartbeat_timeout_s: float = 10.0  # vehicle lost after this long without a HEARTBEAT (lossy links: see paper.toml)
    state_timeout_s: float = 1.0  # vehicle lost after this long without ATTITUDE / LOCAL_POSITION_NED
    prestream_s: float = 1.0  # PX4 wants setpoints for >= 1 s before OFFBOARD (COM_OF_LOSS_T)
    mode_retries: int = 5  # OFFBOARD / arm requests, with back-off 0.25, 0.5, 1, 2, 4 s
    command_ack_timeout_s: float = 0.3  # an arm / mode request's ACK is waited for this long (no setpoints meanwhile)
    reentry_timeout_s: float = 60.0  # after the vehicle leaves offboard, wait this long for it to re-enter
    reentry_hold_s: float = 1.0  # on re-entry: hold where the vehicle stopped this long, then re-join the mission
    state_rate_hz: float = 1000.0  # ATTITUDE and LOCAL_POSITION_NED rate asked of the vehicle in real time
    min_state_rate_hz: float = 20.0  # a refused rate request steps down (x0.8) to no lower than this
    ready_timeout_s: float = 120.0  # before arming: wait this long for the estimator and local position
    arm_timeout_s: float = 30.0  # arming is retried (about 1 Hz) while prearm checks settle, this long
    guided_timeout_s: float = 0.5  # ArduCopter's GUID_TIMEOUT is lowered to this (its time) where it is longer
    # ArduCopter's hand-back hold: "brake" (BRAKE, no pilot needed) or "loiter" (LOITER flies the pilot's sticks)
    ardupilot_hold: str = "brake"
    telemetry_rate_hz: float = 50.0  # Zenoh publishing rate, apart from the control loop
    zenoh_prefix: str = "ssnn_appc"  # keys are <prefix>/<vehicle>/...
    land_timeout_s: float = 120.0  # after a mission's land marker: LAND must end in a disarm within this
    tlog_max_mb: float = 64.0  # flight.tlog + flight.tlog.1 together at most this (MiB); 0: no cap (--no-tlog: none)
    # the link's latency (offboard/service/latency.py): "predict" the state forward by the measured delay, or "off"
    latency_compensation: str = "predict"
    latency_max_ms: float = 100.0  # the prediction horizon's cap; an excess beyond it is the vehicle's clock moving
    latency_window_s: float = 2.0  # the minimum offset and the minimum TIMESYNC round trip are taken over this
    latency_residual_s: float = 0.2  # time constant of the model's residual acceleration (0: the model alone)
    timesync_rate_hz: float = 10.0  # TIMESYNC requests to the vehicle per second in real time (0: none)
    # --sim --lockstep: "shared" runs the flight loop and the built-in vehicle on one CPU (they take turns), "any"
    # leaves them to the scheduler, "split" gives each a CPU of its own where each spins for the other's datagram
    # (offboard/service/affinity.py)
    lockstep_cpu: str = "shared"
    lockstep_spin_us: float = 1000.0  # "split": how long each end spins before it sleeps (us; 0: never spins)
    _choices: typing.ClassVar = {"latency_compensation": LATENCY_COMPENSATIONS, "lockstep_cpu": LOCKSTEP_CPUS,
                                 "ardupilot_hold": ARDUPILOT_HOLDS}
