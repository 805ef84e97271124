"""The one configuration loader: TOML (``configs/*.toml``) into typed, frozen dataclasses.

Every section of ``configs/paper.toml`` is one dataclass of :mod:`offboard.config_schema` (re-exported here).
Keys are checked: an unknown section or key, a missing key, a value of the wrong type or a list of the wrong length
raises :class:`ConfigError` naming the file, section and key. Per-axis lists become ``numpy`` float arrays. Units
are in the key names (SI, angles in radians).

How a configuration is composed, in this order (:func:`load_config`):

1. **extends**: a file whose top level says ``extends = "paper.toml"`` (a path relative to that file) is laid over
   its base, section by section and key by key (a key it gives replaces the base's, lists whole). Bases may extend
   further bases; a cycle is an error.
2. **overrides**: ``--set section.key=value`` (:func:`parse_override`), in the order given; the value is read as
   TOML (``[50, 50, 50]``, ``2.5``, ``false``), a bare word as a string. An unknown section or key is an error
   that names it.
3. **[plant]** (what the simulated vehicle is) takes every key of **[model]** (what the controller believes) that
   it does not give itself, so ``--set plant.mass_kg=2.5`` makes only the vehicle heavier.
4. types, lengths and the checks of :func:`_validate`.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import re
import tomllib
import typing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .config_schema import (CENTRE_LAYOUTS, DISTURBANCE_KINDS, FTDO_OBSERVER_FORMS, AirframeConfig,  # noqa: F401
                            ControllerGains, DisturbanceConfig, EnvelopeConfig, FilterConfig, FTDOConfig,
                            LimitsConfig, ModelParams, NoiseConfig, EstimatorConfig, OutcomeConfig, ReadingsConfig, ScenarioParams,
                            ServiceConfig, SimbridgeConfig, SSNNConfig, Vec)
from .config_guards import FollowConfig, SetpointConfig, SimplexConfig, SupervisorConfig, TuningConfig  # noqa: F401
from .config_checks import flight_checks, gain_checks, range_checks
from .config_schema import NOISE_PROFILES
from .config_schema import frozen_vec as _vec
from .paths import shipped_config

__all__ = [
    "ConfigError",
    "ModelParams",
    "ScenarioParams",
    "DisturbanceConfig",
    "NoiseConfig",
    "ReadingsConfig",
    "OutcomeConfig",
    "AirframeConfig",
    "LimitsConfig",
    "EnvelopeConfig",
    "FilterConfig",
    "ControllerGains",
    "SSNNConfig",
    "FTDOConfig",
    "ServiceConfig",
    "SupervisorConfig",
    "FollowConfig",
    "SimplexConfig",
    "SimbridgeConfig",
    "SetpointConfig",
    "TuningConfig",
    "Config",
    "load_config",
    "config_from_dict",
    "config_to_dict",
    "parse_override",
    "coerce_value",
    "check_keys",
    "toml_value",
    "toml_literal",
    "read_document",
    "read_toml",
    "DISTURBANCE_KINDS",
    "FTDO_OBSERVER_FORMS",
    "CENTRE_LAYOUTS",
]


class ConfigError(ValueError):
    """A configuration file is malformed: says which file, section and key. ``problem`` is what is wrong with the
    value without where it is (``must be true or false, got 1``), for a caller that names the place its own way."""

    def __init__(self, message: str, problem: str = ""):
        super().__init__(message)
        self.problem = problem or message


@dataclass(frozen=True)
class Config:
    """The whole effective configuration, one attribute per TOML section.

    ``model`` is what the controller believes, ``plant`` what the simulated vehicle is (offline and simbridge);
    ``plant=None`` means the same as ``model``. ``plant_keys`` are the [plant] keys given explicitly (the others
    follow [model], also under :func:`replace`); ``overrides`` the ``--set`` texts applied, in order."""

    model: ModelParams
    scenario: ScenarioParams
    envelope: EnvelopeConfig
    filter: FilterConfig
    controller: ControllerGains
    ssnn: SSNNConfig
    ftdo: FTDOConfig
    service: ServiceConfig = ServiceConfig()
    plant: ModelParams | None = None
    disturbance: DisturbanceConfig = DisturbanceConfig()
    noise: NoiseConfig = NoiseConfig()
    estimator: EstimatorConfig = EstimatorConfig()
    readings: ReadingsConfig = ReadingsConfig()
    outcome: OutcomeConfig = OutcomeConfig()
    airframe: AirframeConfig = AirframeConfig()
    limits: LimitsConfig = LimitsConfig()
    supervisor: SupervisorConfig = SupervisorConfig()
    follow: FollowConfig = FollowConfig()
    simplex: SimplexConfig = SimplexConfig()
    simbridge: SimbridgeConfig = SimbridgeConfig()
    setpoint: SetpointConfig = SetpointConfig()
    tuning: TuningConfig = TuningConfig()
    source: str = "<dict>"
    plant_keys: tuple[str, ...] = ()
    overrides: tuple[str, ...] = ()

    def __post_init__(self):
        if self.plant is None:
            object.__setattr__(self, "plant", self.model)


_SECTIONS: dict[str, type] = {
    "model": ModelParams,
    "plant": ModelParams,
    "scenario": ScenarioParams,
    "disturbance": DisturbanceConfig,
    "noise": NoiseConfig,
    "estimator": EstimatorConfig,
    "readings": ReadingsConfig,
    "outcome": OutcomeConfig,
    "airframe": AirframeConfig,
    "limits": LimitsConfig,
    "envelope": EnvelopeConfig,
    "filter": FilterConfig,
    "controller": ControllerGains,
    "ssnn": SSNNConfig,
    "ftdo": FTDOConfig,
    "service": ServiceConfig,
    "supervisor": SupervisorConfig,
    "follow": FollowConfig,
    "simplex": SimplexConfig,
    "simbridge": SimbridgeConfig,
    "setpoint": SetpointConfig,
    "tuning": TuningConfig,
}
_OPTIONAL_SECTIONS = {"service", "plant", "disturbance", "noise", "estimator", "readings", "outcome", "airframe", "limits",
                      "supervisor", "follow", "simplex", "simbridge", "setpoint", "tuning"}
# keys that moved: (section, key) -> where they are now
_MOVED = {("scenario", "disturbance"): '[disturbance] kind ("paper" or "none")',
          ("scenario", "disturbance_jump_s"): "[disturbance] jump_s"}


def _names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def _check_names(raw: dict, where: str) -> None:
    """Every section and key of one document (a file, or the overrides) is known; else say which is not."""
    unknown = sorted(k for k in raw if k not in _SECTIONS)
    if unknown:
        raise ConfigError(f"{where}: unknown section(s) {', '.join(unknown)}; known: {', '.join(_SECTIONS)}")
    for section, body in raw.items():
        if not isinstance(body, dict):
            raise ConfigError(f"{where}: [{section}] must be a table of keys, got {body!r}")
        for key in body:
            if (section, key) in _MOVED:
                raise ConfigError(f"{where}: [{section}] {key} has moved to {_MOVED[section, key]}")
        check_keys(body, _names(_SECTIONS[section]), f"{where}: [{section}]")


def check_keys(raw: dict, known: typing.Sequence[str], at: str) -> None:
    """Every key of the table ``raw`` is one of ``known``; else a :class:`ConfigError` "<at> has unknown key(s)
    ...; known: ..." (the one wording of a config section, a mission's tables and a sweep's)."""
    bad = sorted(set(raw) - set(known))
    if bad:
        raise ConfigError(f"{at} has unknown key(s) {', '.join(bad)}; known: {', '.join(known) or 'none'}")


def coerce_value(value, kind, key: str, length: int | None, finite: bool = True):
    """One TOML value as the field's type (``key`` names it in the error): the one coercer of a config field, a
    mission's segment and header, a sweep's numbers and a --set value. ``kind`` is np.ndarray (a list of numbers,
    of ``length`` if given, always finite), bool, int, float (finite, or with ``finite=False`` also +-inf: a
    mission's endless hover; never nan) or str. The :class:`ConfigError` says "<key> <problem>"."""
    def refuse(problem: str):
        return ConfigError(f"{key} {problem}", problem)

    if kind is np.ndarray:
        if not isinstance(value, (list, tuple, np.ndarray)) or any(_as_float(v) is None for v in value):
            raise refuse(f"must be a list of {length or ''}{' ' if length else ''}numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise refuse(f"must have {length} entries, got {len(value)}")
        if not all(math.isfinite(_as_float(v)) for v in value):
            raise refuse(f"must be finite, got {list(value)!r}")
        return _vec(*value)
    if kind is bool:
        if not isinstance(value, bool):
            raise refuse(f"must be true or false, got {value!r}")
        return value
    if kind is int:
        if not isinstance(value, int) or isinstance(value, bool):
            raise refuse(f"must be an integer, got {value!r}")
        return value
    if kind is float:
        out = _as_float(value)
        if out is None or math.isnan(out) or (finite and not math.isfinite(out)):
            raise refuse(f"must be a {'finite ' if finite else ''}number, got {value!r}")
        return out
    if kind is str:
        if not isinstance(value, str):
            raise refuse(f"must be a string, got {value!r}")
        return value
    raise TypeError(f"unsupported config field type {kind!r} for {key}")  # pragma: no cover - teach it here


def _as_float(v) -> float | None:
    """A real number (not a bool) as a float; None for anything else, nan for an integer too large for a float
    (an endless value is written inf)."""
    if not isinstance(v, numbers.Real) or isinstance(v, bool):
        return None
    try:
        return float(v)
    except OverflowError:
        return math.nan


def _coerce(cls: type, section: str, raw: dict, where: str, set_by: dict | None = None):
    """The section as ``cls``; a bad value is blamed on its ``--set`` text when ``set_by[(section, key)]`` has one
    (a value from the command line is not the file's fault), else on the file ``where``."""
    hints = typing.get_type_hints(cls)
    lengths, choices = getattr(cls, "_lengths", {}), getattr(cls, "_choices", {})
    names = _names(cls)
    check_keys(raw, names, f"{where}: [{section}]")
    defaults = {f.name for f in dataclasses.fields(cls)
                if f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING}
    missing = [n for n in names if n not in raw and n not in defaults]
    if missing:
        raise ConfigError(f"{where}: [{section}] is missing key(s) {', '.join(missing)}")
    values = {}
    for name in (n for n in names if n in raw):  # the others have defaults
        key = f"--set {set_by[section, name]}: [{section}] {name}" if set_by and (section, name) in set_by \
            else f"{where}: [{section}] {name}"
        values[name] = coerce_value(raw[name], hints[name], key, lengths.get(name))
        if name in choices and values[name] not in choices[name]:
            raise ConfigError(f"{key} must be one of {', '.join(choices[name])}, got {values[name]!r}")
    return cls(**values)


def config_from_dict(raw: dict, where: str = "<dict>", overrides: typing.Sequence[str] = ()) -> Config:
    """Build a :class:`Config` from a parsed TOML document, after the ``--set`` texts ``overrides``."""
    raw = {k: dict(v) if isinstance(v, dict) else v for k, v in raw.items()}
    _check_names(raw, where)
    set_by = {}  # (section, key) -> the --set text that gave it
    for text in overrides:
        section, key, value = parse_override(text)
        raw.setdefault(section, {})[key] = value
        set_by[section, key] = text
    _apply_noise_profile(raw, where)
    parts = {}
    for section, cls in _SECTIONS.items():
        if section == "plant":
            continue
        if section not in raw:
            if section in _OPTIONAL_SECTIONS:
                parts[section] = cls()
                continue
            raise ConfigError(f"{where}: missing section [{section}]")
        parts[section] = _coerce(cls, section, raw[section], where, set_by)
    plant_raw = raw.get("plant", {})
    parts["plant"] = _coerce(ModelParams, "plant", {**raw["model"], **plant_raw}, where, set_by) \
        if plant_raw else None
    cfg = Config(**parts, source=where, plant_keys=tuple(plant_raw), overrides=tuple(overrides))
    _validate(cfg, where, set_by)
    return cfg


def _apply_noise_profile(raw: dict, where: str) -> None:
    """[noise] profile = NAME: the keys of ``configs/noise/NAME.toml``'s [noise] under the ones written (in place)."""
    noise = raw.get("noise", {})
    name = noise.get("profile", "none")
    if name == "none" or name not in NOISE_PROFILES:
        return  # (an unknown name is refused by the section's own check, with the choices)
    path = shipped_config(f"noise/{name}.toml")
    try:
        base = tomllib.loads(path.read_text("utf-8")).get("noise", {})
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{where}: [noise] profile {name!r}: cannot read {path}: {exc}") from exc
    raw["noise"] = {**base, **noise}


def parse_override(text: str) -> tuple[str, str, object]:
    """``section.key=value`` -> (section, key, value): the value read as TOML, a bare word as a string. The
    section and key must exist (:class:`ConfigError` names what does not)."""
    name, sep, value = text.partition("=")
    section, dot, key = name.strip().partition(".")
    if not sep or not dot or not section or not key or "." in key:
        raise ConfigError(f"--set {text!r}: expected section.key=value (e.g. plant.mass_kg=2.5)")
    if section not in _SECTIONS:
        raise ConfigError(f"--set {text}: unknown section [{section}]; known: {', '.join(_SECTIONS)}")
    if key not in _names(_SECTIONS[section]):
        raise ConfigError(f"--set {text}: [{section}] has no key {key}; known: "
                          f"{', '.join(_names(_SECTIONS[section]))}")
    return section, key, toml_value(value.strip())


def toml_value(text: str):
    """``text`` read as one TOML value (2.5, [50.0, 50.0], true, "x"); a bare word that is no TOML value is the
    string itself (``gust``, as in disturbance.kind=gust). The one reader of a value given as text: --set, a sweep's
    results table."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def toml_literal(value) -> str:
    """A value as TOML text, the way ``--set`` reads it back: 2.5, 3, true, "gust", [50.0, 50.0, 50.0]
    (:func:`toml_value`'s inverse)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"{value!r} is not a finite number")
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_literal(v) for v in value) + "]"
    raise ConfigError(f"{value!r} cannot be a --set value (a number, boolean, string or list)")


def _validate(cfg: Config, where: str, set_by: dict | None = None) -> None:
    """The checks across keys; a failed one is blamed on the ``--set`` texts of its section or keys, if any."""
    env, sc, nn = cfg.envelope, cfg.scenario, cfg.ssnn
    checks = [
        (sc.dt_s > 0, "[scenario] dt_s must be > 0"),
        (sc.duration_s > 0, "[scenario] duration_s must be > 0"),
        (sc.log_decimation >= 1, "[scenario] log_decimation must be >= 1"),
        (bool(np.all(env.rho0 > env.rho_inf)), "[envelope] rho0 must exceed rho_inf (docs/design.md §5 reading of (18))"),
        (bool(np.all(env.rho_inf > 0)), "[envelope] rho_inf must be > 0"),
        (0.0 < env.clamp_fraction < 1.0, "[envelope] clamp_fraction must be in (0, 1)"),
        (bool(np.all(cfg.filter.time_constant_s > 0)), "[filter] time_constant_s must be > 0"),
        (0.0 < cfg.filter.q_m < 1.0 < cfg.filter.q_n, "[filter] needs 0 < q_m < 1 < q_n"),
        (1 <= nn.min_neurons <= nn.initial_neurons <= nn.max_neurons,
         "[ssnn] needs 1 <= min_neurons <= initial_neurons <= max_neurons"),
        (0.0 < nn.split_threshold_G < 1.0, "[ssnn] split_threshold_G must be in (0, 1)"),
        (nn.revise_every_steps >= 1, "[ssnn] revise_every_steps must be >= 1"),
    ]
    for name in ("model", "plant"):
        m = getattr(cfg, name)
        checks += [(m.thrust_max_N > 0 and bool(np.all(m.torque_max_N_m > 0)),
                    f"[{name}] saturation limits must be > 0"),
                   (m.mass_kg > 0 and bool(np.all(m.inertia_kg_m2 > 0)), f"[{name}] mass and inertia must be > 0"),
                   (m.motor_time_constant_s >= 0, f"[{name}] motor_time_constant_s must be >= 0"),
                   (abs(float(np.sum(m.rotor_thrust_curve)) - 1.0) < 1e-6 and m.rotor_thrust_curve[0] >= 0
                    and m.rotor_thrust_curve[1] >= 0 and 0.0 <= m.thrust_model_factor <= 1.0,
                    f"[{name}] rotor_thrust_curve must be >= 0 at u = 0, rising, sum to 1, and thrust_model_factor "
                    "in [0, 1]")]
    d, o = cfg.disturbance, cfg.outcome
    checks += [
        (d.scale >= 0 and d.jump_scale >= 0, "[disturbance] scale and jump_scale must be >= 0"),
        (d.burst_scale >= 0 and d.burst_duration_s >= 0, "[disturbance] burst_scale and burst_duration_s must be >= 0"),
        (bool(np.all(d.channel_scale >= 0)), "[disturbance] channel_scale must be >= 0"),
        (d.gust_peak_m_s2 >= 0 and d.gust_peak_rad_s2 >= 0, "[disturbance] gust peaks must be >= 0"),
        (0 < d.gust_duration_s <= d.gust_period_s, "[disturbance] needs 0 < gust_duration_s <= gust_period_s"),
        (min(cfg.noise.position_m, cfg.noise.velocity_m_s, cfg.noise.attitude_rad, cfg.noise.rate_rad_s,
             cfg.noise.position_drift_m, cfg.noise.velocity_drift_m_s, cfg.noise.delay_s,
             cfg.noise.state_rate_hz) >= 0, "[noise] standard deviations, delay_s and state_rate_hz must be >= 0"),
        (cfg.estimator.position_noise_m > 0 and cfg.estimator.velocity_noise_m_s > 0
         and cfg.estimator.jerk_intensity > 0, "[estimator] noise levels and jerk_intensity must be > 0"),
        (cfg.estimator.fast_step_hz >= 0 and 0 <= cfg.estimator.delay_s <= 0.1,
         "[estimator] fast_step_hz must be >= 0 and delay_s in [0, 0.1] s"),
        (cfg.noise.drift_time_constant_s > 0 and 0 <= cfg.noise.jitter < 1,
         "[noise] needs drift_time_constant_s > 0 and 0 <= jitter < 1"),
        (cfg.noise.delay_s <= 1.0 and cfg.noise.state_rate_hz <= 1.0 / sc.dt_s,
         "[noise] needs delay_s <= 1 s and state_rate_hz <= the plant's rate 1/dt_s"),
        (o.lost_threshold_m > 0 and o.settle_s >= 0 and o.startup_lost_threshold_m >= o.lost_threshold_m,
         "[outcome] needs lost_threshold_m > 0, settle_s >= 0 and startup_lost_threshold_m >= lost_threshold_m"),
        (d.seed >= 0 and cfg.noise.seed >= 0 and nn.centre_seed >= 0, "seeds must be >= 0"),
    ]
    checks += flight_checks(cfg)
    checks += gain_checks(cfg)
    checks += range_checks(cfg, _SECTIONS)
    for ok, msg in checks:
        if not ok:
            raise ConfigError(_blame(msg, where, set_by or {}))


def _blame(msg: str, where: str, set_by: dict) -> str:
    """A failed check's message, blamed on the --set texts of the keys it names (by their first word: "mass"
    for mass_kg) in its section, else on those of its section, else on the file."""
    ours = [(s, k, t) for (s, k), t in set_by.items() if f"[{s}]" in msg or "[" not in msg]
    named = [t for s, k, t in ours if re.search(rf"\b{re.escape(k.split('_')[0])}", msg)]
    blamed = named or [t for s, k, t in ours if f"[{s}]" in msg]
    return f"--set {', '.join(blamed)} (on {where}): {msg}" if blamed else f"{where}: {msg}"


def read_toml(path: Path, what: str = "config", via: str = "") -> dict:
    """A TOML file as a dict, or a :class:`ConfigError` naming it (``what``: config, mission, sweep spec; ``via``
    says who asked for it): the one reader of a config, a mission and a sweep spec."""
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {path}{via}: {exc.strerror or exc}") from exc
    try:
        return tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc


def _read_document(path: Path, chain: tuple[Path, ...] = ()) -> dict:
    """One file as a TOML document, laid over the documents it ``extends`` (each checked for unknown names)."""
    raw = read_toml(path, via=f" (extended by {chain[-1]})" if chain else "")
    base_name = raw.pop("extends", None)
    _check_names(raw, str(path))
    if base_name is None:
        return raw
    if not isinstance(base_name, str) or not base_name:
        raise ConfigError(f"{path}: extends must be a file name (a string), got {base_name!r}")
    base_path = (path.parent / base_name).resolve()
    if base_path in chain + (path.resolve(),):
        raise ConfigError(f"{path}: extends {base_name} makes a cycle")
    merged = _read_document(base_path, chain + (path.resolve(),))
    for section, body in raw.items():  # section by section, key by key
        merged[section] = {**merged.get(section, {}), **body}
    return merged


def read_document(path: str | Path) -> dict:
    """A configuration file as the TOML document it means, laid over its ``extends`` bases, names checked but not
    yet typed: :func:`config_from_dict` turns it (with overrides) into a :class:`Config`. The sweep sends this
    document to its workers, so they need no files."""
    return _read_document(Path(path))


def load_config(path: str | Path, overrides: typing.Sequence[str] = ()) -> Config:
    """Read and check a TOML configuration file (with its ``extends`` bases), then apply the ``--set`` texts."""
    path = Path(path)
    return config_from_dict(_read_document(path), where=str(path), overrides=overrides)


def config_to_dict(cfg: Config) -> dict:
    """The effective configuration as plain JSON-able data (for config.json and the Zenoh config queryable):
    every section with every key, [plant] in full, and the ``--set`` texts that were applied."""
    out: dict = {"source": cfg.source, "overrides": list(cfg.overrides)}
    for section in _SECTIONS:
        obj = getattr(cfg, section)
        out[section] = {f.name: (getattr(obj, f.name).tolist() if isinstance(getattr(obj, f.name), np.ndarray)
                                 else getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    return out


def replace(cfg: Config, **sections) -> Config:
    """Copy of ``cfg`` with whole sections, or single keys as ``section__key=value``, replaced (for tests/tuning).

    [plant] keys not set explicitly (``plant__key`` here, or in the file) keep following [model]."""
    parts = {s: getattr(cfg, s) for s in _SECTIONS}
    plant_keys = set(cfg.plant_keys)
    for key, value in sections.items():
        section, _, name = key.partition("__")
        if name:
            if isinstance(value, (list, tuple)):
                value = _vec(*value)
            parts[section] = dataclasses.replace(parts[section], **{name: value})
            if section == "plant":
                plant_keys.add(name)
        else:
            parts[section] = value
            if section == "plant":
                plant_keys = set(_names(ModelParams))
    plant = parts["plant"]
    parts["plant"] = dataclasses.replace(parts["model"], **{k: getattr(plant, k) for k in plant_keys}) \
        if plant_keys else None
    return Config(**parts, source=cfg.source, plant_keys=tuple(sorted(plant_keys)), overrides=cfg.overrides)
