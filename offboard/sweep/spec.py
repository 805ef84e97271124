"""The sweep spec (``python -m offboard sweep SPEC.toml``): a TOML file read into typed, frozen dataclasses.

::

    [sweep]
    name = "robustness"                 # the default output folder is runs/sweep-<name>
    config = "../paper.toml"            # the base configuration (relative to this file), with its extends
    mission = "paper"                   # optional: a built-in name or a mission file (relative to this file);
                                        # default: the config's [scenario] mission; an axis on
                                        # scenario.mission (built-in names) flies each cell's own
    duration_s = 60.0                   # optional: simulated seconds (default: the mission's, as `simulate`)
    controllers = ["ssnn-appc", "rbf", "none", "ft-do"]
    repeats = 1                         # runs per cell; repeat r sets every key of repeat_seeds to seed + r
    seed = 0
    repeat_seeds = ["noise.seed", "disturbance.seed"]
    set = ["supervisor.enabled=true"]   # --set texts for every run
    map = ["disturbance.scale", "model.thrust_max_N"]   # the outcome map's x and y axes (default: the first two)

    [[axis]]                            # one table per axis; the cells are the product of all axes
    key = "disturbance.scale"           # any --set key
    values = [0.5, 1.0, 2.0]            # a list (any TOML values, lists too) ...
    # range = {start = 25.0, stop = 45.0, num = 3}      # ... or evenly spaced, both ends included
    # range = {start = 25, stop = 45, step = 10}        # ... or by a step (integers stay integers)
    # random = {low = 1.8, high = 2.6, n = 4, seed = 1} # ... or uniform samples (log = true: log-uniform)

A random axis draws with ``numpy.random.default_rng(seed)`` (default seed: the sweep's seed + the axis' number,
from 1) and rounds to 6 significant digits, so the same spec gives the same cells everywhere. Every mistake is a
:class:`~offboard.config.ConfigError` with one line naming the file and the key: an unknown table or key, an empty
axis, a bad range, an unknown --set key or controller, a duplicated axis, a map axis that is not an axis. A value
that a --set key refuses (e.g. a negative mass) is not a spec error: that cell fails, and the sweep records it.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import (ConfigError, check_keys, coerce_value, config_from_dict, parse_override, read_document,
                      read_toml, toml_literal)
from ..control.registry import CONTROLLERS
from ..mission import load_mission
from ..mission.builtin import BUILTIN_NAMES

__all__ = ["Axis", "SweepSpec", "load_spec", "toml_literal"]

_SWEEP_KEYS = ("name", "config", "mission", "duration_s", "controllers", "repeats", "seed", "repeat_seeds", "set",
               "map")
_AXIS_KEYS = ("key", "values", "range", "random")


@dataclass(frozen=True)
class Axis:
    """One axis: a --set key and the values it takes, in order; ``kind`` is how they were given."""

    key: str
    values: tuple
    kind: str = "values"  # "values", "range" or "random"
    how: str = ""  # how the values were given, for the digest ("range 25..45, 3 values")


@dataclass(frozen=True)
class SweepSpec:
    """A whole sweep: what every run shares, the axes, the controllers and the repeats."""

    path: Path
    name: str
    config: Path
    config_document: dict  # the base config, extends resolved (:func:`offboard.config.read_document`)
    mission: str  # a built-in name or an absolute mission file path
    duration_s: float | None
    controllers: tuple[str, ...]
    repeats: int
    seed: int
    repeat_seeds: tuple[str, ...]
    fixed: tuple[str, ...]
    axes: tuple[Axis, ...]
    map_axes: tuple[str, ...]  # one or two axis keys

    @property
    def n_cells(self) -> int:
        return math.prod(len(a.values) for a in self.axes) * len(self.controllers) * self.repeats

    def axis(self, key: str) -> Axis:
        return next(a for a in self.axes if a.key == key)


def _number(raw: dict, name: str, where: str, required: bool = True):
    """The number ``raw[name]`` as written (an int stays an int: it names the cells), checked as a config float."""
    v = raw.get(name)
    if v is None and not required:
        return None
    coerce_value(v, float, f"{where}: {name}", None)
    return v


def _range_values(raw, where: str) -> tuple[tuple, str]:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: range must be a table {{start, stop, num}} or {{start, stop, step}}")
    check_keys(raw, ("start", "stop", "num", "step"), where)
    start, stop = _number(raw, "start", where), _number(raw, "stop", where)
    if ("num" in raw) == ("step" in raw):
        raise ConfigError(f"{where}: range needs exactly one of num or step")
    if stop < start:
        raise ConfigError(f"{where}: range stop {stop} is below start {start}")
    if "num" in raw:
        num = coerce_value(raw["num"], int, f"{where}: range num", None)
        if num < 1:
            raise ConfigError(f"{where}: range num must be an integer >= 1, got {num!r}")
        if num == 1 and stop != start:
            raise ConfigError(f"{where}: range num = 1 needs start = stop")
        values = tuple(float(v) for v in np.linspace(start, stop, num))
        return values, f"range {start:g}..{stop:g}, {num} values"
    step = _number(raw, "step", where)
    if step <= 0:
        raise ConfigError(f"{where}: range step must be > 0, got {step!r}")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    if n > 100_000:
        raise ConfigError(f"{where}: range gives {n} values (at most 100000)")
    ints = all(isinstance(raw[k], int) for k in ("start", "stop", "step"))
    values = tuple(start + i * step if ints else float(start + i * step) for i in range(n))
    return values, f"range {start:g}..{stop:g} step {step:g}, {n} values"


def _random_values(raw, where: str, default_seed: int) -> tuple[tuple, str]:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: random must be a table {{low, high, n, seed, log}}")
    check_keys(raw, ("low", "high", "n", "seed", "log"), where)
    low, high = _number(raw, "low", where), _number(raw, "high", where)
    n = coerce_value(raw.get("n"), int, f"{where}: random n", None)
    seed = coerce_value(raw.get("seed", default_seed), int, f"{where}: random seed", None)
    log = coerce_value(raw.get("log", False), bool, f"{where}: random log", None)
    if not 1 <= n <= 100_000:
        raise ConfigError(f"{where}: random n must be an integer from 1 to 100000, got {n!r}")
    if seed < 0:
        raise ConfigError(f"{where}: random seed must be an integer >= 0, got {seed!r}")
    if not high > low or (log and low <= 0):
        raise ConfigError(f"{where}: random needs low < high" + (" and low > 0 with log" if log else ""))
    rng = np.random.default_rng(seed)
    draws = np.exp(rng.uniform(np.log(low), np.log(high), n)) if log else rng.uniform(low, high, n)
    values = tuple(float(f"{v:.6g}") for v in draws)
    return values, f"random {'log-' if log else ''}uniform {low:g}..{high:g}, {n} samples, seed {seed}"


def _axis(raw, n: int, where: str, seed: int) -> Axis:
    at = f"{where}: [[axis]] {n}"
    if not isinstance(raw, dict):
        raise ConfigError(f"{at} must be a table")
    check_keys(raw, _AXIS_KEYS, at)
    key = raw.get("key")
    if not isinstance(key, str) or not key:
        raise ConfigError(f"{at}: key must be a --set key such as plant.mass_kg")
    at = f"{where}: axis {key}"
    given = [k for k in ("values", "range", "random") if k in raw]
    if len(given) != 1:
        raise ConfigError(f"{at}: give exactly one of values, range or random")
    kind = given[0]
    if kind == "values":
        values = raw["values"]
        if not isinstance(values, list):
            raise ConfigError(f"{at}: values must be a list")
        values, how = tuple(values), f"{len(values)} values"
    elif kind == "range":
        values, how = _range_values(raw["range"], at)
    else:
        values, how = _random_values(raw["random"], at, seed + n)
    if not values:
        raise ConfigError(f"{at}: the axis is empty (no values)")
    try:
        for v in values:
            parse_override(f"{key}={toml_literal(v)}")  # an unknown section or key names itself
    except ConfigError as exc:
        raise ConfigError(f"{at}: {exc}") from None
    return Axis(key, values, kind, how)


def _strings(raw: dict, name: str, where: str, default: tuple) -> tuple[str, ...]:
    v = raw.get(name, list(default))
    if not isinstance(v, list) or not all(isinstance(x, str) and x for x in v):
        raise ConfigError(f"{where}: {name} must be a list of strings, got {v!r}")
    return tuple(v)


def _int(raw: dict, name: str, where: str, default: int, lo: int) -> int:
    v = coerce_value(raw.get(name, default), int, f"{where}: {name}", None)
    if v < lo:
        raise ConfigError(f"{where}: {name} must be an integer >= {lo}, got {v!r}")
    return v


def _relative(spec_dir: Path, name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else (spec_dir / p).resolve()


def _mission_name(raw: dict, spec_dir: Path, document: dict, where: str) -> str:
    name = raw.get("mission")
    if name is None:
        name = document.get("scenario", {}).get("mission", "paper")
    elif not isinstance(name, str) or not name:
        raise ConfigError(f"{where}: mission must be a built-in name or a file, got {name!r}")
    elif name not in BUILTIN_NAMES:
        name = str(_relative(spec_dir, name))
    try:
        load_mission(name)
    except ConfigError as exc:  # it names the mission file; say which spec asked for it
        raise ConfigError(f"{where}: [sweep] mission: {exc}") from None
    return name


def _sweep_table(doc: dict, where: str) -> dict:
    unknown = sorted(set(doc) - {"sweep", "axis"})
    if unknown:
        raise ConfigError(f"{where}: unknown table(s) {', '.join(unknown)}; known: sweep, axis")
    raw = doc.get("sweep")
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: needs a [sweep] table (with at least config and controllers)")
    check_keys(raw, _SWEEP_KEYS, f"{where}: [sweep]")
    return raw


def _check_base(spec: SweepSpec, where: str) -> None:
    """The base config with the fixed --set texts, and with the first value of every axis, must load."""
    try:
        config_from_dict(spec.config_document, str(spec.config), spec.fixed)
    except ConfigError as exc:
        raise ConfigError(f"{where}: the base config with [sweep] set does not load: {exc}") from exc
    seeds = set(spec.repeat_seeds)
    for key in spec.repeat_seeds:
        parse_override(f"{key}=0")
    keys = [a.key for a in spec.axes]
    dup = sorted({k for k in keys if keys.count(k) > 1} | (seeds & set(keys)))
    if dup:
        raise ConfigError(f"{where}: key(s) {', '.join(dup)} given twice (as two axes, or as an axis and a "
                          f"repeat seed)")
    for key in spec.map_axes:
        if key not in keys:
            raise ConfigError(f"{where}: map axis {key} is not an axis; axes: {', '.join(keys) or 'none'}")


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec (module docstring); ConfigError names the file and key of a mistake."""
    path = Path(path)
    where = str(path)
    doc = read_toml(path, "sweep spec")
    raw = _sweep_table(doc, where)
    spec_dir = path.resolve().parent
    if not isinstance(raw.get("config"), str):
        raise ConfigError(f"{where}: [sweep] config must name the base config file (e.g. \"../paper.toml\")")
    config = _relative(spec_dir, raw["config"])
    document = read_document(config)
    controllers = _strings(raw, "controllers", f"{where}: [sweep]", ())
    bad = [c for c in controllers if c not in CONTROLLERS]
    if not controllers or bad or len(set(controllers)) != len(controllers):
        raise ConfigError(f"{where}: [sweep] controllers must be distinct names of {', '.join(CONTROLLERS)}, "
                          f"got {list(controllers)}")
    seed = _int(raw, "seed", f"{where}: [sweep]", 0, 0)
    axes_raw = doc.get("axis", [])
    if not isinstance(axes_raw, list):
        raise ConfigError(f"{where}: axes are [[axis]] tables")
    axes = tuple(_axis(a, i + 1, where, seed) for i, a in enumerate(axes_raw))
    duration = _number(raw, "duration_s", f"{where}: [sweep]", required=False)
    if duration is not None and duration <= 0:
        raise ConfigError(f"{where}: [sweep] duration_s must be > 0, got {duration}")
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not name or "/" in name:
        raise ConfigError(f"{where}: [sweep] name must be a plain word, got {name!r}")
    map_axes = _strings(raw, "map", f"{where}: [sweep]", tuple(a.key for a in axes[:2]))
    if len(map_axes) > 2 or (axes and not map_axes):
        raise ConfigError(f"{where}: [sweep] map names one or two axes, got {list(map_axes)}")
    spec = SweepSpec(
        path=path.resolve(), name=name, config=config, config_document=document,
        mission=_mission_name(raw, spec_dir, document, where),
        duration_s=None if duration is None else float(duration), controllers=controllers,
        repeats=_int(raw, "repeats", f"{where}: [sweep]", 1, 1), seed=seed,
        repeat_seeds=_strings(raw, "repeat_seeds", f"{where}: [sweep]", ("noise.seed", "disturbance.seed")),
        fixed=_strings(raw, "set", f"{where}: [sweep]", ()), axes=axes, map_axes=map_axes)
    _check_base(spec, where)
    return spec


def cell_grid(spec: SweepSpec):
    """Every (axis values, controller, repeat) of the sweep, in the table's order: the axes vary slowest first,
    then the controllers, then the repeats."""
    for values in itertools.product(*(a.values for a in spec.axes)):
        for controller in spec.controllers:
            for repeat in range(spec.repeats):
                yield tuple(zip((a.key for a in spec.axes), values)), controller, repeat


def replace_spec(spec: SweepSpec, **changes) -> SweepSpec:
    return dataclasses.replace(spec, **changes)
