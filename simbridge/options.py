"""Everything the built-in vehicle can be told, with its defaults (the CLI in ``__main__`` maps onto this).

Defaults marked (PX4) / (AP) are the real autopilots' values, with sources in
``../shared/reference/mavlink-autopilots.md``; values marked OURS are simbridge's choice and say why.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from offboard.mavlink.protocol import M
from offboard.model.stock_loops import STOCK_PARAM_DEFAULTS
from offboard.paths import DEFAULT_CONFIG

__all__ = ["BridgeOptions", "DEFAULT_CONFIG", "PERSONALITIES", "STREAM_IDS", "DEFAULT_RATES_HZ", "DEFAULT_PARAMS",
           "STOCK_PARAMS", "STIFF_LOOP_PARAMS", "personality_params"]

PERSONALITIES = ("px4", "ardupilot")

# messages simbridge can stream, by name -> MAVLink id
STREAM_IDS = {name: getattr(M, "MAVLINK_MSG_ID_" + name) for name in (
    "HEARTBEAT", "SYS_STATUS", "SYSTEM_TIME", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
    "ATTITUDE_TARGET", "ACTUATOR_CONTROL_TARGET", "EXTENDED_SYS_STATE", "HOME_POSITION")}

# Default stream rates (Hz). PX4: the SITL GCS-link overrides of px4-rc.mavlink (ATTITUDE, ATTITUDE_QUATERNION,
# ATTITUDE_TARGET, LOCAL_POSITION_NED at 50 Hz), SYS_STATUS / EXTENDED_SYS_STATE at the normal-link 1 Hz,
# SYSTEM_TIME at the onboard-link 1 Hz. ArduCopter: every stream group defaults to 0 Hz; HEARTBEAT is always 1 Hz.
DEFAULT_RATES_HZ = {
    "px4": {"HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "SYSTEM_TIME": 1.0, "ATTITUDE": 50.0, "ATTITUDE_QUATERNION": 50.0,
            "LOCAL_POSITION_NED": 50.0, "ATTITUDE_TARGET": 50.0, "ACTUATOR_CONTROL_TARGET": 0.0,
            "EXTENDED_SYS_STATE": 1.0, "HOME_POSITION": 0.0},
    "ardupilot": {"HEARTBEAT": 1.0, "SYS_STATUS": 0.0, "SYSTEM_TIME": 0.0, "ATTITUDE": 0.0,
                  "ATTITUDE_QUATERNION": 0.0, "LOCAL_POSITION_NED": 0.0, "ATTITUDE_TARGET": 0.0,
                  "ACTUATOR_CONTROL_TARGET": 0.0, "EXTENDED_SYS_STATE": 0.0, "HOME_POSITION": 0.0},
}

# The few parameters each personality knows (PARAM_REQUEST_READ / _LIST / PARAM_SET). Values are the autopilots'
# defaults. name -> (value, MAV_PARAM_TYPE).
REAL32, INT32, INT16, INT8 = (M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_INT16,
                              M.MAV_PARAM_TYPE_INT8)
DEFAULT_PARAMS = {
    "px4": {
        "COM_OF_LOSS_T": (1.0, REAL32),       # s, offboard signal timeout (PX4 commander_params.c)
        "COM_DISARM_PRFLT": (10.0, REAL32),   # s, auto-disarm if armed and no takeoff; <= 0 disables
        "COM_DISARM_LAND": (2.0, REAL32),     # s, auto-disarm after landing; <= 0 disables
        "MIS_TAKEOFF_ALT": (2.5, REAL32),     # m, AUTO/TAKEOFF altitude above home
        "MPC_LAND_SPEED": (0.7, REAL32),      # m/s, AUTO/LAND descent speed
        "MC_ROLL_P": (60.0, REAL32),          # 1/s, attitude P (PX4 default 6.5; OURS, see inner_loop.InnerLoopGains)
        "MC_PITCH_P": (60.0, REAL32),         # 1/s (PX4 default 6.5)
        "MC_YAW_P": (15.0, REAL32),           # 1/s (PX4 default 2.8)
        "SIM_RATE_BW_RP": (200.0, REAL32),    # rad/s, rate-loop bandwidth roll/pitch (OURS; PX4 tunes MC_*RATE_P)
        "SIM_RATE_BW_Y": (80.0, REAL32),      # rad/s, rate-loop bandwidth yaw (OURS)
        "MC_ROLLRATE_MAX": (220.0, REAL32),   # deg/s, body-rate limit (PX4 default)
        "MC_PITCHRATE_MAX": (220.0, REAL32),  # deg/s (PX4 default)
        "MC_YAWRATE_MAX": (200.0, REAL32),    # deg/s (PX4 default)
    },
    "ardupilot": {
        "GUID_OPTIONS": (0.0, INT32),         # bit 3 (8): SET_ATTITUDE_TARGET thrust is thrust, not climb rate
        "GUID_TIMEOUT": (3.0, REAL32),        # s, guided angle/rate setpoint timeout (no mode change)
        "WPNAV_SPEED_UP": (250.0, REAL32),    # cm/s, climb rate at thrust = 1 (climb-rate thrust meaning)
        "WPNAV_SPEED_DN": (150.0, REAL32),    # cm/s, descent rate at thrust = 0
        "LAND_SPEED": (50.0, INT16),          # cm/s, final descent speed in LAND
        "DISARM_DELAY": (10.0, INT8),         # s, auto-disarm on the ground; 0 disables
        "ATC_ANG_RLL_P": (60.0, REAL32),      # 1/s, attitude P (ArduCopter default 4.5; OURS, see inner_loop)
        "ATC_ANG_PIT_P": (60.0, REAL32),      # 1/s (ArduCopter default 4.5)
        "ATC_ANG_YAW_P": (15.0, REAL32),      # 1/s (ArduCopter default 4.5)
        "SIM_RATE_BW_RP": (200.0, REAL32),    # rad/s, rate-loop bandwidth roll/pitch (OURS)
        "SIM_RATE_BW_Y": (80.0, REAL32),      # rad/s, rate-loop bandwidth yaw (OURS)
        "ATC_RATE_R_MAX": (220.0, REAL32),    # deg/s, body-rate limit (ArduCopter: 0 = none; OURS: PX4's values)
        "ATC_RATE_P_MAX": (220.0, REAL32),    # deg/s
        "ATC_RATE_Y_MAX": (200.0, REAL32),    # deg/s
    },
}

# The stiff profile's inner-loop parameters ([simbridge] inner_loop = "stiff", the paper frame's): the stock profile
# replaces exactly these with STOCK_PARAMS.
STIFF_LOOP_PARAMS = frozenset({"MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P", "SIM_RATE_BW_RP", "SIM_RATE_BW_Y",
                               "ATC_ANG_RLL_P", "ATC_ANG_PIT_P", "ATC_ANG_YAW_P"})


# The stock profile ([simbridge] inner_loop = "stock", the airframe files'): the autopilots' own defaults, from the
# one table of the loops' code (offboard.model.stock_loops.STOCK_PARAM_DEFAULTS, with their sources), as REAL32.
STOCK_PARAMS = {personality: {name: (value, REAL32) for name, value in table.items()}
                for personality, table in STOCK_PARAM_DEFAULTS.items()}


def personality_params(personality: str, profile: str) -> dict:
    """The parameter table (name -> (default, MAV_PARAM_TYPE)) of a personality under an inner-loop profile."""
    table = dict(DEFAULT_PARAMS[personality])
    if profile == "stock":
        table = {k: v for k, v in table.items() if k not in STIFF_LOOP_PARAMS}
        table.update(STOCK_PARAMS[personality])
    return table


@dataclass
class BridgeOptions:
    """One simbridge instance. Addresses are (host, port); ``bind`` port 0 picks a free port."""

    personality: str = "px4"
    config: Path = DEFAULT_CONFIG
    sysid: int = 1  # (PX4) SITL MAV_SYS_ID = instance + 1
    compid: int = 1  # (PX4/AP) the autopilot is component 1
    bind: tuple[str, int] = ("127.0.0.1", 0)
    target: tuple[str, int] = ("127.0.0.1", 14550)  # (PX4) sends to 127.0.0.1:14550 until it learns a peer
    peers: tuple = ()  # more (host, port) that always get the streams, as the target does (--peer)
    overrides: tuple[str, ...] = ()  # --set section.key=value on the config ([plant], [disturbance], [noise] ...)
    disturbance: bool | None = None  # None: the config's [disturbance]; False: none (--no-disturbance)
    push: tuple | None = None  # ((fx, fy, fz) N paper frame, start_s, duration_s) on the scenario clock (--push)
    initial_position_m: tuple[float, float, float] | None = None  # paper frame (z up); None: the scenario's
    initial_yaw_rad: float | None = None  # paper psi; None: the scenario's
    lockstep: bool = False
    # OURS: one control period per setpoint in lockstep. 1 ms = the plant step and the paper's controller period,
    # so a service stepping once per state message runs at the paper's 1 kHz.
    lockstep_period_s: float = 0.001
    # with [noise] state_rate_hz: each setpoint buys lockstep_period_s (the controller's own fast step), the estimate
    # comes on its own schedule inside it, and every answer carries SYSTEM_TIME (the clock) and the state frame only
    # when an estimate fell due (--lockstep-fast-step; the service's [estimator] fast_step_hz). False: each setpoint
    # buys the gap to the next estimate
    lockstep_fast_step: bool = False
    lockstep_spin_s: float = 0.0  # --lockstep-spin-us: a lockstep read spins this long before it sleeps (s)
    rates_hz: dict = field(default_factory=dict)  # overrides of DEFAULT_RATES_HZ[personality]
    params: dict = field(default_factory=dict)  # overrides of DEFAULT_PARAMS[personality] values
    loss: float = 0.0
    delay_ms: float = 0.0
    duplicate: float = 0.0
    seed: int = 0
    signing_key: bytes | None = None
    signing_state_path: Path | None = None  # where the signing stream timestamps persist (None: not at all)
    duration_s: float | None = None  # stop after this much simulated time
    timeout_s: float | None = None  # stop after this much wall time (a safety net for tests and scripts)
    stats_path: Path | None = None  # write the counters as JSON here on exit
    truth_path: Path | None = None  # write the true and the streamed position (CSV, scenario clock) here on exit
    # issue 21: after a hand-over (offboard left while armed and airborne) the autopilot's hold / LAND is flown this
    # long (s of sim time; in lockstep on simbridge's own clock once the client stops), or until landed and disarmed;
    # 0: not watched, a lockstep stop is immediate, as before. OURS: 20 s (simbridge.ending.DEFAULT_AFTER_HANDOVER_S says why)
    after_handover_s: float = 20.0
    hover_radius_m: float = 1.0  # OURS: "hovering" = within this of the hand-over point at the window's end
    ending_path: Path | None = None  # where the window ended (JSON, simbridge.ending), written when it closes
    # OURS: the geodetic origin of the local frame, for HOME_POSITION. PX4 SITL's default home (Zurich).
    origin_lat_deg: float = 47.397742
    origin_lon_deg: float = 8.545594
    origin_alt_m: float = 488.0
    verbose: bool = False
