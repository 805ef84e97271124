"""The Zenoh telemetry schema (docs/design.md §7), as dataclasses: the one definition of what each topic carries.

From these classes come the JSON payloads (:meth:`TelemetrySnapshot.to_topics`, the one place the JSON is
written), the dashboard's parsing (:func:`decode_topic`) and the table of docs/telemetry.md
(:func:`markdown_table`; a test checks the document holds exactly that table). Every field says its unit and
meaning next to it. The field names, their order and the JSON shapes are a contract with external dashboards:
change them only on purpose.

Paper frame throughout (world x, y horizontal, z up; ZYX Euler angles; Euler rates), SI units; the setpoint topic
also shows what went on the wire (MAVLink frames, normalised).
"""

from __future__ import annotations

import json
import typing
from dataclasses import dataclass, field, fields

import numpy as np

from ..control.types import AXES, AXIS_CHANNEL, CHANNEL_NAMES, ControlOutput, Internals, Reference, VehicleState
from .setpoints import WireSetpoint

__all__ = ["VehicleTopic", "EnvelopeAxis", "EnvelopeTopic", "NetworkTopic", "SetpointTopic", "LinkTopic",
           "TuningTopic", "TelemetrySnapshot",
           "TOPICS", "decode_topic", "markdown_table"]


def _f(unit: str, doc: str, n: int | None = None):
    """A schema field: its unit ("" for none), what it means and, for an array, its length (for the docs table)."""
    return field(metadata={"unit": unit, "doc": doc, "n": n})


def _floats(v) -> list[float]:
    return [float(x) for x in v]


@dataclass
class VehicleTopic:
    """``telemetry``: the vehicle's state, its reference and the tracking errors."""

    time_s: float = _f("s", "since offboard entry (the reference clock)")
    mode: str = _f("", "the autopilot's mode name (`OFFBOARD`, `GUIDED_NOGPS`, `AUTO_LOITER` ...)")
    armed: bool = _f("", "the HEARTBEAT's armed flag")
    position_m: list[float] = _f("m", "p, z up", 3)
    velocity_m_s: list[float] = _f("m/s", "v", 3)
    euler_rad: list[float] = _f("rad", "Theta = phi, theta, psi", 3)
    euler_rate_rad_s: list[float] = _f("rad/s", "Euler rates dTheta/dt", 3)
    reference_m: list[float] = _f("m", "p_d", 3)
    position_error_m: list[float] = _f("m", "e_p1 = p - p_d", 3)
    attitude_error_rad: list[float] = _f("rad", "e_a1 = Theta - hat Theta_d", 3)

    @classmethod
    def of(cls, t_s: float, mode: str, armed: bool, st: VehicleState, ref: Reference, ins: Internals):
        return cls(t_s, mode, armed, st.position_m.tolist(), st.velocity_m_s.tolist(), st.euler_rad.tolist(),
                   st.euler_rate_rad_s.tolist(), ref.position_m.tolist(), ins.position_error_m.tolist(),
                   ins.attitude_error_rad.tolist())


@dataclass
class EnvelopeAxis:
    """One axis of the prescribed-performance envelope (18)-(25)."""

    e: float = _f("m, rad", "tracking error (m for x y z, rad for phi theta psi)")
    rho: float = _f("m, rad", "envelope rho (18)")
    lower: float = _f("m, rad", "= -rho")
    upper: float = _f("m, rad", "= rho")
    eps: float = _f("", "transformed error (24)")
    delta_u: float = _f("", "saturation auxiliary (19) of the axis' saturation channel")
    violations: int = _f("steps", "steps with \\|e\\| >= rho so far")
    widened: int = _f("steps", "steps whose envelope the controller itself widened so far (its containment and "
                      "torque floor, control/envelope.py; 0 where it has none)")


@dataclass
class EnvelopeTopic:
    """``envelope``: the envelope of every axis."""

    time_s: float = _f("s", "since offboard entry")
    axes: dict[str, EnvelopeAxis] = _f("", "one entry per axis: " + " ".join(f"`{a}`" for a in AXES))

    @classmethod
    def of(cls, t_s: float, ins: Internals):
        e = np.concatenate([ins.position_error_m, ins.attitude_error_rad])
        axes = {a: EnvelopeAxis(float(e[i]), float(ins.rho[i]), -float(ins.rho[i]), float(ins.rho[i]),
                                float(ins.eps[i]), float(ins.delta_u[AXIS_CHANNEL[i]]), int(ins.violations[i]),
                                int(ins.contained[i] + ins.floored[i]))
                for i, a in enumerate(AXES)}
        return cls(t_s, axes)

    @classmethod
    def from_json(cls, d: dict):
        return cls(d["time_s"], {a: EnvelopeAxis(**v) for a, v in d["axes"].items()})


@dataclass
class NetworkTopic:
    """``ssnn/position``, ``ssnn/attitude``: one self-structuring network (5)-(9), (45)-(49)."""

    neurons: int = _f("", "neurons now")
    splits: int = _f("", "neurons added so far")
    prunes: int = _f("", "neurons deleted so far")
    weight_norm: float = _f("", "\\|\\|hat W\\|\\|_F")
    d_hat: list[float] = _f("m/s^2, rad/s^2", "hat D = hat W^T h (45) (position, attitude network)", 3)
    mu_hat: list[float] = _f("", "robust-term estimates (49)", 3)

    @classmethod
    def of(cls, ins: Internals, which: int):
        """``which``: 0 the position network, 1 the attitude network (the controller's Internals)."""
        sl = slice(3 * which, 3 * which + 3)
        return cls(int(ins.neurons[which]), int(ins.splits[which]), int(ins.prunes[which]),
                   float(ins.weight_norm[which]), ins.d_hat[sl].tolist(), ins.mu_hat[sl].tolist())


@dataclass
class SetpointTopic:
    """``setpoint``: what was last sent, and what the controller asked for."""

    time_s: float = _f("s", "since offboard entry")
    mode: str = _f("", "`attitude`, `rates` or `torque` (`--output`)")
    thrust: float = _f("0..1", "thrust as sent")
    thrust_N: float = _f("N", "tau_f after saturation (4)")
    torque_N_m: list[float] = _f("N m", "tau_omega after saturation (4), paper frame", 3)
    q: list[float] = _f("", "attitude quaternion NED <- FRD, w x y z (sent in `attitude` mode)", 4)
    rates_frd_rad_s: list[float] = _f("rad/s", "body rates, FRD (sent in `rates` mode)", 3)
    saturated: dict[str, bool] = _f("", "true/false per channel: " + " ".join(f"`{c}`" for c in CHANNEL_NAMES))

    @classmethod
    def of(cls, t_s: float, sp: WireSetpoint, out: ControlOutput, q, rates_frd):
        return cls(t_s, sp.mode.value, sp.thrust01, float(out.thrust_N), out.torque_N_m.tolist(), _floats(q),
                   _floats(rates_frd), dict(zip(CHANNEL_NAMES, (bool(v) for v in out.saturated))))


@dataclass
class LinkTopic:
    """``link``: the link's latency as measured, and the compensation's horizon (offboard/service/latency.py)."""

    time_s: float = _f("s", "since offboard entry")
    compensation: str = _f("", "`predict`, `off` (`[service] latency_compensation`) or `lockstep` (no delay)")
    delay_ms: float = _f("ms", "one-way delay of the latest state: the TIMESYNC floor + its excess over the "
                               "window's fastest state")
    rtt_ms: float = _f("ms", "the latest TIMESYNC round trip; -1 while the autopilot has answered none")
    horizon_ms: float = _f("ms", "how far ahead the controller's state was predicted this step (0: not at all)")
    timesync_answers: int = _f("", "TIMESYNC answers received so far")

    @classmethod
    def of(cls, t_s: float, compensation: str, delay_s: float, rtt_s: float | None, horizon_s: float,
           answers: int):
        return cls(t_s, compensation, 1000.0 * delay_s, -1.0 if rtt_s is None else 1000.0 * rtt_s,
                   1000.0 * horizon_s, int(answers))

    @classmethod
    def none(cls) -> "LinkTopic":
        return cls(0.0, "off", 0.0, -1.0, 0.0, 0)


@dataclass
class TuningTopic:
    """``tuning``: [tuning] auto (issue 20, offboard/setpoints.py ``AutoLead``): the autopilot's attitude response as
    fitted in flight, and what the service set from it; summary.json ``tuning`` has the same, with every fit."""

    time_s: float = _f("s", "since offboard entry")
    auto: bool = _f("", "[tuning] auto is fitting (on, and the `attitude` output); false: nothing below moves")
    lead_s: float = _f("s", "the lead on Theta_d in use (the file's `[setpoint] attitude_lead_s` until the first fit)")
    file_lead_s: float = _f("s", "the file's lead")
    floor_scale: float = _f("", "the file's position floors rho_inf times this (1: the file's; never lowered)")
    floors_m: list[float] = _f("m", "the position floors rho_inf x, y, z set from the fit ([] while the file's stand)")
    fits_tried: int = _f("", "fits tried so far (one every `[tuning] refit_s` after `first_fit_s`)")
    fits_used: int = _f("", "of those, the fits that explained the window (`min_r2`, a stable lag)")
    lag_s: float = _f("s", "the last used fit's equivalent lag, its time constant plus its dead time (what the lead "
                           "cancels; inner_loop_fit.py); -1 before the first")
    r2: float = _f("", "the share of the measured attitude's variance the last used fit explains; -1 before the first")

    @classmethod
    def of(cls, t_s: float, tuner) -> "TuningTopic":
        """From the encoder's ``AutoLead`` (None: [tuning] auto off or another output): its fields as they stand,
        not its ``report()``, which lists every fit (this runs at the telemetry rate, in the flight loop)."""
        if tuner is None:
            return cls.none(t_s)
        last = tuner.last_used
        return cls(t_s, True, float(tuner.lead_s), float(tuner.initial_lead_s), float(tuner.floor_scale),
                   _floats(tuner.floors_m or []), len(tuner.fits), int(tuner.fits_used),
                   -1.0 if last is None else float(last.time_constant_s + last.delay_s),
                   -1.0 if last is None else float(last.r2))

    @classmethod
    def none(cls, t_s: float = 0.0) -> "TuningTopic":
        return cls(t_s, False, 0.0, 0.0, 1.0, [], 0, 0, -1.0, -1.0)


# key (under <prefix>/<vehicle>/) -> what it carries, in publishing order
TOPICS: dict[str, type] = {"telemetry": VehicleTopic, "envelope": EnvelopeTopic, "ssnn/position": NetworkTopic,
                           "ssnn/attitude": NetworkTopic, "setpoint": SetpointTopic, "link": LinkTopic,
                           "tuning": TuningTopic}
OTHER_KEYS = {"config": "queryable: the effective configuration (every section of the TOML), JSON",
              "alive": "liveliness token: present while the service runs"}


@dataclass
class TelemetrySnapshot:
    """One control step as the Zenoh topics show it; built at the telemetry rate, encoded off the control loop."""

    time_s: float
    sysid: int
    telemetry: VehicleTopic
    envelope: EnvelopeTopic
    ssnn_position: NetworkTopic
    ssnn_attitude: NetworkTopic
    setpoint: SetpointTopic
    link: LinkTopic = field(default_factory=LinkTopic.none)
    tuning: TuningTopic = field(default_factory=TuningTopic.none)

    def to_topics(self) -> dict[str, bytes]:
        """Key -> JSON payload: the one place the payloads are written (``dataclasses.asdict``'s dict, built without
        its deep copies: a fifth of the cost, the same JSON; tests/test_service_parts.py)."""
        parts = (self.telemetry, self.envelope, self.ssnn_position, self.ssnn_attitude, self.setpoint, self.link,
                 self.tuning)
        return {key: _dumps(_plain(part)).encode() for key, part in zip(TOPICS, parts)}


_dumps = json.JSONEncoder().encode
_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def _plain(x):
    """What ``dataclasses.asdict`` gives for the schema's values (dataclasses, dicts, lists and scalars), for JSON:
    a list of scalars is passed as it is, not copied element by element."""
    names = _FIELD_NAMES.get(type(x))
    if names is None and hasattr(x, "__dataclass_fields__"):
        names = _FIELD_NAMES[type(x)] = tuple(f.name for f in fields(x))
    if names is not None:
        return {n: _plain(getattr(x, n)) for n in names}
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)) and x and (isinstance(x[0], (dict, list, tuple))
                                               or hasattr(x[0], "__dataclass_fields__")):
        return [_plain(v) for v in x]
    return x


def decode_topic(topic: str, payload: dict):
    """A received payload as its dataclass; None for an unknown topic or a payload that does not fit the schema."""
    cls = TOPICS.get(topic)
    if cls is None or not isinstance(payload, dict):
        return None
    try:
        if hasattr(cls, "from_json"):
            return cls.from_json(payload)
        return cls(**{f.name: payload[f.name] for f in fields(cls)})
    except (KeyError, TypeError, AttributeError):
        return None


# ------------------------------------------------------------------------------------------------- the docs table

_JSON_TYPES = {float: "number", int: "integer", bool: "boolean", str: "string"}


def _json_type(tp, n: int | None = None) -> str:
    origin = typing.get_origin(tp)
    if origin is list:
        return f"{_json_type(typing.get_args(tp)[0])}[{n if n else ''}]"
    if origin is dict:
        return "object"
    return _JSON_TYPES.get(tp, "object")


def _rows(cls, prefix: str = ""):
    hints = typing.get_type_hints(cls)
    for f in fields(cls):
        tp = hints[f.name]
        yield f"{prefix}{f.name}", _json_type(tp, f.metadata["n"]), f.metadata["unit"] or "-", f.metadata["doc"]
        args = typing.get_args(tp)
        if typing.get_origin(tp) is dict and args and hasattr(args[1], "__dataclass_fields__"):
            yield from _rows(args[1], f"{prefix}{f.name}.<axis>.")


def markdown_table() -> str:
    """The table of docs/telemetry.md: every key, every field, its JSON type, unit and meaning."""
    lines = ["| key | field | JSON | unit | meaning |", "|---|---|---|---|---|"]
    keys_of = {}
    for key, cls in TOPICS.items():
        keys_of.setdefault(cls, []).append(key)
    for cls, keys in keys_of.items():
        label = ", ".join(f"`{k}`" for k in keys)
        for name, json_type, unit, doc in _rows(cls):
            lines.append(f"| {label} | `{name}` | {json_type} | {unit} | {doc} |")
    for key, doc in OTHER_KEYS.items():
        lines.append(f"| `{key}` | - | - | - | {doc} |")
    return "\n".join(lines) + "\n"
