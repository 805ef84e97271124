"""The one configuration loader: TOML (``configs/*.toml``) into typed, frozen dataclasses.

Every section of ``configs/paper.toml`` is one dataclass below. Keys are checked: an unknown key, a missing key or a
list of the wrong length raises :class:`ConfigError` naming the file, section and key. Per-axis lists become
``numpy`` float arrays. Units are in the key names (SI, angles in radians).
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "ConfigError",
    "ModelParams",
    "ScenarioParams",
    "EnvelopeConfig",
    "FilterConfig",
    "ControllerGains",
    "SSNNConfig",
    "FTDOConfig",
    "ServiceConfig",
    "Config",
    "load_config",
    "config_to_dict",
]


class ConfigError(ValueError):
    """A configuration file is malformed: says which file, section and key."""


Vec = np.ndarray  # a per-axis float array; its length is given by the ``_lengths`` of each dataclass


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
    _lengths: typing.ClassVar = {"inertia_kg_m2": 3, "drag_position_K_N_s_m": 3, "drag_attitude_K_N_m_s": 3,
                                 "torque_max_N_m": 3}


@dataclass(frozen=True)
class ScenarioParams:
    """The simulation study: duration, step, initial state, disturbance switch."""

    duration_s: float
    dt_s: float
    initial_position_m: Vec
    initial_euler_rad: Vec
    desired_yaw_rad: float
    disturbance: bool
    disturbance_jump_s: float
    log_decimation: int
    _lengths: typing.ClassVar = {"initial_position_m": 3, "initial_euler_rad": 3}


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
    _lengths: typing.ClassVar = {"rho0": 6, "rho_inf": 6, "gamma_1_s": 6, "k1": 6, "k2": 6, "beta_lower": 6,
                                 "beta_upper": 6, "excess_cap": 4}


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
    _lengths: typing.ClassVar = {"time_constant_s": 6, "p1": 6, "p2": 6, "sigma": 6, "eta0": 6,
                                 "attitude_reference_time_constant_s": 3}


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
    _lengths: typing.ClassVar = {k: 3 for k in ("kp1", "kp2", "kp3", "kp4", "ka1", "ka2", "ka3", "ka4")}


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
    _lengths: typing.ClassVar = {"kp5": 3, "kp6": 3, "ka5": 3, "ka6": 3}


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
    heartbeat_timeout_s: float = 3.0  # vehicle lost after this long without a HEARTBEAT (MAVSDK's 3 s)
    state_timeout_s: float = 1.0  # vehicle lost after this long without ATTITUDE / LOCAL_POSITION_NED
    prestream_s: float = 1.0  # PX4 wants setpoints for >= 1 s before OFFBOARD (COM_OF_LOSS_T)
    mode_retries: int = 5  # OFFBOARD / arm requests, with back-off 0.25, 0.5, 1, 2, 4 s
    reentry_timeout_s: float = 60.0  # after the vehicle leaves offboard, wait this long for it to re-enter
    state_rate_hz: float = 1000.0  # ATTITUDE and LOCAL_POSITION_NED rate asked of the vehicle in real time
    telemetry_rate_hz: float = 50.0  # Zenoh publishing rate, apart from the control loop
    zenoh_prefix: str = "ssnn_appc"  # keys are <prefix>/<vehicle>/...
    land_timeout_s: float = 120.0  # after a mission's land marker: LAND must end in a disarm within this


@dataclass(frozen=True)
class Config:
    """The whole effective configuration, one attribute per TOML section."""

    model: ModelParams
    scenario: ScenarioParams
    envelope: EnvelopeConfig
    filter: FilterConfig
    controller: ControllerGains
    ssnn: SSNNConfig
    ftdo: FTDOConfig
    service: ServiceConfig = ServiceConfig()
    source: str = "<dict>"


_SECTIONS: dict[str, type] = {
    "model": ModelParams,
    "scenario": ScenarioParams,
    "envelope": EnvelopeConfig,
    "filter": FilterConfig,
    "controller": ControllerGains,
    "ssnn": SSNNConfig,
    "ftdo": FTDOConfig,
    "service": ServiceConfig,
}
_OPTIONAL_SECTIONS = {"service"}


def _coerce(cls: type, section: str, raw: dict, where: str):
    hints = typing.get_type_hints(cls)
    lengths = getattr(cls, "_lengths", {})
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(raw) - set(names))
    if unknown:
        raise ConfigError(f"{where}: [{section}] has unknown key(s) {', '.join(unknown)}; known: {', '.join(names)}")
    defaults = {f.name for f in dataclasses.fields(cls)
                if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING}
    missing = [n for n in names if n not in raw and n not in defaults]
    if missing:
        raise ConfigError(f"{where}: [{section}] is missing key(s) {', '.join(missing)}")
    values = {}
    for name in names:
        if name not in raw:
            continue  # has a default
        value, kind = raw[name], hints[name]
        key = f"{where}: [{section}] {name}"
        if kind is Vec or kind == "Vec" or kind is np.ndarray:
            if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                      for v in value):
                raise ConfigError(f"{key} must be a list of numbers, got {value!r}")
            if name in lengths and len(value) != lengths[name]:
                raise ConfigError(f"{key} must have {lengths[name]} entries, got {len(value)}")
            arr = np.asarray(value, dtype=float)
            arr.setflags(write=False)
            values[name] = arr
        elif kind is bool:
            if not isinstance(value, bool):
                raise ConfigError(f"{key} must be true or false, got {value!r}")
            values[name] = value
        elif kind is int:
            if not isinstance(value, int) or isinstance(value, bool):
                raise ConfigError(f"{key} must be an integer, got {value!r}")
            values[name] = value
        elif kind is float:
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                raise ConfigError(f"{key} must be a number, got {value!r}")
            values[name] = float(value)
        elif kind is str:
            if not isinstance(value, str):
                raise ConfigError(f"{key} must be a string, got {value!r}")
            values[name] = value
        else:  # pragma: no cover - a new field type must be taught here
            raise TypeError(f"unsupported config field type {kind!r} for {name}")
    return cls(**values)


def config_from_dict(raw: dict, where: str = "<dict>") -> Config:
    """Build a :class:`Config` from a parsed TOML document (all sections required, nothing extra)."""
    unknown = sorted(set(raw) - set(_SECTIONS))
    if unknown:
        raise ConfigError(f"{where}: unknown section(s) {', '.join(unknown)}; known: {', '.join(_SECTIONS)}")
    parts = {}
    for section, cls in _SECTIONS.items():
        if section not in raw:
            if section in _OPTIONAL_SECTIONS:
                parts[section] = cls()
                continue
            raise ConfigError(f"{where}: missing section [{section}]")
        parts[section] = _coerce(cls, section, raw[section], where)
    cfg = Config(**parts, source=where)
    _validate(cfg, where)
    return cfg


def _validate(cfg: Config, where: str) -> None:
    env, sc, nn = cfg.envelope, cfg.scenario, cfg.ssnn
    checks = [
        (sc.dt_s > 0, "[scenario] dt_s must be > 0"),
        (sc.duration_s > 0, "[scenario] duration_s must be > 0"),
        (sc.log_decimation >= 1, "[scenario] log_decimation must be >= 1"),
        (bool(np.all(env.rho0 > env.rho_inf)), "[envelope] rho0 must exceed rho_inf (DESIGN 5 reading of (18))"),
        (bool(np.all(env.rho_inf > 0)), "[envelope] rho_inf must be > 0"),
        (0.0 < env.clamp_fraction < 1.0, "[envelope] clamp_fraction must be in (0, 1)"),
        (bool(np.all(cfg.filter.time_constant_s > 0)), "[filter] time_constant_s must be > 0"),
        (0.0 < cfg.filter.q_m < 1.0 < cfg.filter.q_n, "[filter] needs 0 < q_m < 1 < q_n"),
        (1 <= nn.min_neurons <= nn.initial_neurons <= nn.max_neurons,
         "[ssnn] needs 1 <= min_neurons <= initial_neurons <= max_neurons"),
        (0.0 < nn.split_threshold_G < 1.0, "[ssnn] split_threshold_G must be in (0, 1)"),
        (nn.revise_every_steps >= 1, "[ssnn] revise_every_steps must be >= 1"),
        (cfg.model.thrust_max_N > 0 and bool(np.all(cfg.model.torque_max_N_m > 0)),
         "[model] saturation limits must be > 0"),
    ]
    sv = cfg.service
    for name in ("connect_timeout_s", "heartbeat_timeout_s", "state_timeout_s", "state_rate_hz",
                 "telemetry_rate_hz", "reentry_timeout_s", "land_timeout_s"):
        checks.append((getattr(sv, name) > 0, f"[service] {name} must be > 0"))
    checks.append((sv.prestream_s >= 0, "[service] prestream_s must be >= 0"))
    checks.append((sv.mode_retries >= 1, "[service] mode_retries must be >= 1"))
    checks.append((bool(sv.zenoh_prefix) and "/" not in sv.zenoh_prefix and "*" not in sv.zenoh_prefix,
                   "[service] zenoh_prefix must be one key chunk (no '/' or '*')"))
    for ok, msg in checks:
        if not ok:
            raise ConfigError(f"{where}: {msg}")


def load_config(path: str | Path) -> Config:
    """Read and check a TOML configuration file."""
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read config {path}: {exc.strerror or exc}") from exc
    try:
        raw = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    return config_from_dict(raw, where=str(path))


def config_to_dict(cfg: Config) -> dict:
    """The effective configuration as plain JSON-able data (for summary.json and the Zenoh config queryable)."""
    out: dict = {"source": cfg.source}
    for section in _SECTIONS:
        obj = getattr(cfg, section)
        out[section] = {f.name: (getattr(obj, f.name).tolist() if isinstance(getattr(obj, f.name), np.ndarray)
                                 else getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    return out


def replace(cfg: Config, **sections) -> Config:
    """Copy of ``cfg`` with whole sections, or single keys as ``section__key=value``, replaced (for tests/tuning)."""
    parts = {s: getattr(cfg, s) for s in _SECTIONS}
    for key, value in sections.items():
        if "__" in key:
            section, name = key.split("__", 1)
            if isinstance(value, (list, tuple)):
                value = np.asarray(value, dtype=float)
            parts[section] = dataclasses.replace(parts[section], **{name: value})
        else:
            parts[key] = value
    return Config(**parts, source=cfg.source)
