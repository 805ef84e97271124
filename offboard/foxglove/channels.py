"""The Foxglove channels of one vehicle, the same for the live bridge and for ``flight.mcap``.

Input: the Zenoh topics of docs/telemetry.md as decoded JSON (``telemetry``, ``envelope``, ``ssnn/position``,
``ssnn/attitude``, ``setpoint``), in the order the service publishes them. A recorded run goes through the same
door: :mod:`.record` turns each row of ``controller.csv`` into those topics first. Output, under ``/<vehicle>/``:

| topic | schema | from | what |
|---|---|---|---|
| ``tf`` | ``foxglove.FrameTransform`` | telemetry | ``world`` -> ``<vehicle>``: position, attitude (ZYX Euler as a quaternion) |
| ``reference`` | ``foxglove.PoseInFrame`` | telemetry | the reference p_d in ``world`` (yaw = the vehicle's) |
| ``path``, ``reference_path`` | ``foxglove.PosesInFrame`` | telemetry | flown and reference path: a point every 0.2 s of the flight clock, the last 600, sent every 0.5 s |
| ``telemetry`` | ``ssnn_appc.Telemetry`` (JSON schema) | telemetry | state, reference, errors (vectors as x/y/z or phi/theta/psi fields) |
| ``envelope`` | ``ssnn_appc.Envelope`` | envelope | per axis e, +rho (``upper``), -rho (``lower``), eps, delta_u; violations in all |
| ``ssnn/position``, ``ssnn/attitude`` | ``ssnn_appc.Network`` | ssnn/* | neurons, splits, prunes, weight norm, hat D, mu_hat |
| ``setpoint`` | ``ssnn_appc.Setpoint`` | setpoint | mode, thrust (0..1 and N), torques (N m) |
| ``saturation`` | ``ssnn_appc.Saturation`` | setpoint + envelope | 1/0 per channel saturated, ``any``, delta_u per channel |

Paper frame = ENU world and FLU body, z up, which is Foxglove's convention: positions go over unchanged. Message
times are the flight clock (s since offboard entry) plus an anchor (0 for a recording; the wall clock at the
vehicle's first sample for the live bridge).
"""

from __future__ import annotations

import math
from collections import deque

from ..control.types import ATTITUDE_AXES, AXES, AXIS_CHANNEL, CHANNEL_NAMES, POSITION_AXES

__all__ = ["VehicleChannels", "channel_topics", "SCHEMAS", "PATH_STEP_S", "PATH_SEND_S", "PATH_POINTS"]

PATH_STEP_S = 0.2  # a path point every 0.2 s of flight: 5 Hz is smooth at the missions' 2 m/s (0.4 m apart)
PATH_SEND_S = 0.5  # the path messages twice a second: a 3D view that keeps up without 50 Hz copies of the path
PATH_POINTS = 600  # the last 2 min of flight: bounded, whatever the flight's length

_NUM = {"type": "number"}
_INT = {"type": "integer"}


def _vec(names) -> dict:
    return {"type": "object", "properties": {n: _NUM for n in names}}


_XYZ, _EUL = _vec(POSITION_AXES), _vec(ATTITUDE_AXES)
_ARRAY3 = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}  # as on Zenoh: plot d_hat[0]
_AXIS = {"type": "object", "properties": {k: _NUM for k in ("e", "rho", "lower", "upper", "eps", "delta_u")}}

SCHEMAS: dict[str, dict] = {
    "ssnn_appc.Telemetry": {"type": "object", "title": "ssnn_appc.Telemetry", "properties": {
        "time_s": _NUM, "mode": {"type": "string"}, "armed": {"type": "boolean"}, "position_m": _XYZ,
        "velocity_m_s": _XYZ, "euler_rad": _EUL, "euler_rate_rad_s": _EUL, "reference_m": _XYZ,
        "position_error_m": _XYZ, "position_error_norm_m": _NUM, "attitude_error_rad": _EUL}},
    "ssnn_appc.Envelope": {"type": "object", "title": "ssnn_appc.Envelope", "properties": {
        "time_s": _NUM, **{a: _AXIS for a in AXES}, "violations": _INT}},
    "ssnn_appc.Network": {"type": "object", "title": "ssnn_appc.Network", "properties": {
        "time_s": _NUM, "neurons": _INT, "splits": _INT, "prunes": _INT, "weight_norm": _NUM,
        "d_hat": _ARRAY3, "mu_hat": _ARRAY3}},
    "ssnn_appc.Setpoint": {"type": "object", "title": "ssnn_appc.Setpoint", "properties": {
        "time_s": _NUM, "mode": {"type": "string"}, "thrust": _NUM, "thrust_N": _NUM, "torque_N_m": _EUL}},
    "ssnn_appc.Saturation": {"type": "object", "title": "ssnn_appc.Saturation", "properties": {
        "time_s": _NUM, **{c: _INT for c in CHANNEL_NAMES}, "any": _INT, "delta_u": _vec(CHANNEL_NAMES)}},
}
# topic under /<vehicle>/ -> schema name (typed foxglove.* ones are the SDK's)
_TOPICS = {"tf": "foxglove.FrameTransform", "reference": "foxglove.PoseInFrame", "path": "foxglove.PosesInFrame",
           "reference_path": "foxglove.PosesInFrame", "telemetry": "ssnn_appc.Telemetry",
           "envelope": "ssnn_appc.Envelope", "ssnn/position": "ssnn_appc.Network",
           "ssnn/attitude": "ssnn_appc.Network", "setpoint": "ssnn_appc.Setpoint",
           "saturation": "ssnn_appc.Saturation"}
# how many messages each channel gets per Zenoh snapshot (paths: see PATH_SEND_S)
PER_SNAPSHOT = ("tf", "reference", "telemetry", "envelope", "ssnn/position", "ssnn/attitude", "setpoint",
                "saturation")


def channel_topics(vehicle: str) -> dict[str, str]:
    """Full topic -> schema name of one vehicle's channels."""
    return {f"/{vehicle}/{t}": s for t, s in _TOPICS.items()}


def _quat(phi: float, theta: float, psi: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles (the paper's Theta) -> quaternion (x, y, z, w), body FLU -> world ENU."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def _named(values, names) -> dict:
    return {n: float(v) for n, v in zip(names, values)}


class VehicleChannels:
    """Every channel of one vehicle in one Foxglove context (a WebSocket server's or an MCAP file's)."""

    def __init__(self, vehicle: str, context=None):
        import foxglove
        from foxglove import channels as fc

        self.fg = foxglove
        from foxglove import messages

        self.m = messages
        self.vehicle = vehicle
        self.frame = vehicle
        p = f"/{vehicle}"
        self.tf = fc.FrameTransformChannel(f"{p}/tf", context=context)
        self.reference = fc.PoseInFrameChannel(f"{p}/reference", context=context)
        self.path = fc.PosesInFrameChannel(f"{p}/path", context=context)
        self.reference_path = fc.PosesInFrameChannel(f"{p}/reference_path", context=context)
        self.json = {t: self._json_channel(f"{p}/{t}", s, context) for t, s in _TOPICS.items()
                     if s.startswith("ssnn_appc.")}
        self.counts = {t: 0 for t in channel_topics(vehicle)}
        self.last_t: float | None = None
        self._delta_u = {c: 0.0 for c in CHANNEL_NAMES}
        self._flown: deque = deque(maxlen=PATH_POINTS)
        self._wanted: deque = deque(maxlen=PATH_POINTS)
        self._next_point = self._next_send = -math.inf

    def _json_channel(self, topic: str, schema_name: str, context):
        import json

        schema = self.fg.Schema(name=schema_name, encoding="jsonschema",
                                data=json.dumps(SCHEMAS[schema_name]).encode())
        return self.fg.Channel(topic, schema=schema, message_encoding="json", context=context)

    def _log(self, topic: str, channel, msg, ts_ns: int) -> None:
        channel.log(msg, log_time=ts_ns)
        self.counts[f"/{self.vehicle}/{topic}"] += 1

    def _stamp(self, ts_ns: int):
        return self.m.Timestamp(ts_ns // 1_000_000_000, ts_ns % 1_000_000_000)

    def _pose(self, p, q):
        m = self.m
        return m.Pose(position=m.Vector3(x=p[0], y=p[1], z=p[2]), orientation=m.Quaternion(x=q[0], y=q[1], z=q[2],
                                                                                           w=q[3]))

    def publish(self, topic: str, d: dict, ts_ns: int) -> None:
        """One Zenoh topic's payload (decoded JSON, docs/telemetry.md) onto this vehicle's channels."""
        if topic == "telemetry":
            self._telemetry(d, ts_ns)
        elif topic == "envelope":
            self._envelope(d, ts_ns)
        elif topic in ("ssnn/position", "ssnn/attitude"):
            msg = {"time_s": self.last_t if self.last_t is not None else 0.0, "neurons": int(d["neurons"]),
                   "splits": int(d["splits"]), "prunes": int(d["prunes"]), "weight_norm": float(d["weight_norm"]),
                   "d_hat": [float(v) for v in d["d_hat"]], "mu_hat": [float(v) for v in d["mu_hat"]]}
            self._log(topic, self.json[topic], msg, ts_ns)
        elif topic == "setpoint":
            self._setpoint(d, ts_ns)

    def _telemetry(self, d: dict, ts_ns: int) -> None:
        m, t = self.m, float(d["time_s"])
        p, eul, ref = d["position_m"], d["euler_rad"], d["reference_m"]
        q = _quat(*eul)
        stamp = self._stamp(ts_ns)
        self.last_t = t
        tf = m.FrameTransform(timestamp=stamp, parent_frame_id="world", child_frame_id=self.frame,
                              translation=m.Vector3(x=p[0], y=p[1], z=p[2]),
                              rotation=m.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
        self._log("tf", self.tf, tf, ts_ns)
        yaw = _quat(0.0, 0.0, eul[2])
        self._log("reference", self.reference, m.PoseInFrame(timestamp=stamp, frame_id="world",
                                                             pose=self._pose(ref, yaw)), ts_ns)
        err = d["position_error_m"]
        msg = {"time_s": t, "mode": d["mode"], "armed": bool(d["armed"]),
               "position_m": _named(p, POSITION_AXES), "velocity_m_s": _named(d["velocity_m_s"], POSITION_AXES),
               "euler_rad": _named(eul, ATTITUDE_AXES), "euler_rate_rad_s": _named(d["euler_rate_rad_s"],
                                                                                   ATTITUDE_AXES),
               "reference_m": _named(ref, POSITION_AXES), "position_error_m": _named(err, POSITION_AXES),
               "position_error_norm_m": math.sqrt(sum(float(e) ** 2 for e in err)),
               "attitude_error_rad": _named(d["attitude_error_rad"], ATTITUDE_AXES)}
        self._log("telemetry", self.json["telemetry"], msg, ts_ns)
        self._paths(t, p, q, ref, yaw, stamp, ts_ns)

    def _paths(self, t: float, p, q, ref, yaw, stamp, ts_ns: int) -> None:
        if t < self._next_point - PATH_STEP_S:  # the clock went back: a new flight
            self._flown.clear()
            self._wanted.clear()
            self._next_point = self._next_send = -math.inf
        if t >= self._next_point:
            self._flown.append(self._pose(p, q))
            self._wanted.append(self._pose(ref, yaw))
            self._next_point = t + PATH_STEP_S
        if t >= self._next_send:
            m = self.m
            self._log("path", self.path, m.PosesInFrame(timestamp=stamp, frame_id="world", poses=list(self._flown)),
                      ts_ns)
            self._log("reference_path", self.reference_path,
                      m.PosesInFrame(timestamp=stamp, frame_id="world", poses=list(self._wanted)), ts_ns)
            self._next_send = t + PATH_SEND_S

    def _envelope(self, d: dict, ts_ns: int) -> None:
        msg: dict = {"time_s": float(d["time_s"])}
        total = 0
        for a, v in d["axes"].items():
            msg[a] = {k: float(v[k]) for k in ("e", "rho", "lower", "upper", "eps", "delta_u")}
            total += int(v["violations"])
        msg["violations"] = total
        axes = d["axes"]
        # each channel's delta_u, read off the first axis it drives (all of them carry the same one)
        self._delta_u = {name: float(axes[AXES[AXIS_CHANNEL.index(c)]]["delta_u"])
                         for c, name in enumerate(CHANNEL_NAMES)}
        self._log("envelope", self.json["envelope"], msg, ts_ns)

    def _setpoint(self, d: dict, ts_ns: int) -> None:
        t = float(d["time_s"])
        msg = {"time_s": t, "mode": d["mode"], "thrust": float(d["thrust"]), "thrust_N": float(d["thrust_N"]),
               "torque_N_m": _named(d["torque_N_m"], ATTITUDE_AXES)}
        self._log("setpoint", self.json["setpoint"], msg, ts_ns)
        sat = {c: int(bool(d["saturated"][c])) for c in CHANNEL_NAMES}
        self._log("saturation", self.json["saturation"],
                  {"time_s": t, **sat, "any": int(any(sat.values())), "delta_u": dict(self._delta_u)}, ts_ns)

    def close(self) -> None:
        for ch in (self.tf, self.reference, self.path, self.reference_path, *self.json.values()):
            ch.close()
