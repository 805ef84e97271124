"""Commands and parameters: COMMAND_LONG / COMMAND_INT (exactly one COMMAND_ACK each), arming, SET_MODE,
SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL / REQUEST_MESSAGE / REQUEST_DATA_STREAM, and the PARAM_* protocol."""

from __future__ import annotations

import math

from offboard.mavlink.protocol import ARM_FORCE_MAGIC, M

from ..inner_loop import InnerLoopGains, lag_limited_gains
from ..options import STREAM_IDS, personality_params
from .behaviours import RATE_BANDWIDTH_PARAMS
from .messages import REQUESTABLE
from .params import param_problem
from .setpoints import finite

__all__ = ["CommandsMixin"]


# the state streams a [noise] state_rate_hz caps (ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED)
STATE_STREAM_IDS = (M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
# MESSAGE_INTERVAL interval_us is an int32: the longest interval SET_MESSAGE_INTERVAL can set (and report back)
MAX_INTERVAL_US = 2**31 - 1
# OURS: the streams a client cannot switch off, and the slowest rate (Hz) it may ask of them by
# SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM: HEARTBEAT at MAVLink's 1 Hz (every GCS, and the service's watchdog,
# count on it; ArduCopter sends it at 1 Hz whatever its stream rates). A request below it is DENIED and changes
# nothing; an unsigned link cannot tell a fuzzer from the client, so it holds for everyone. (--rate at start is the
# operator's, not a client's.) The other streams are the client's to set, as on the real autopilots, but only the
# client's: a real autopilot keeps a stream table per link, simbridge one for the target and its peers, so a request
# from any other address (a stranger, who gets no streams) is DENIED too.
STREAM_FLOORS_HZ = {M.MAVLINK_MSG_ID_HEARTBEAT: 1.0}


def _param_id(msg) -> str:
    return msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")


class CommandsMixin:
    """Owns :attr:`params` (name -> [value, MAV_PARAM_TYPE], in PARAM_VALUE order).

    The personality supplies :attr:`refuse` (the MAV_RESULT of a refusal), :attr:`ARM_CHECK_SKIP_CODES`,
    :attr:`DISARM_IN_AIR_MODES`, :attr:`STREAM_GROUPS` and the hooks :meth:`can_arm`,
    :meth:`handle_set_mode_command`, :meth:`handle_set_mode_message`, :meth:`personality_command`,
    :meth:`auto_disarm_after_s`."""

    refuse = M.MAV_RESULT_TEMPORARILY_REJECTED
    ARM_CHECK_SKIP_CODES: tuple[int, ...] = ()  # ARM_DISARM param2 values that arm without pre-arm checks
    DISARM_IN_AIR_MODES: frozenset = frozenset()  # modes that disarm in flight without the force code
    STREAM_GROUPS: dict = {}  # REQUEST_DATA_STREAM group -> stream names (empty: the message is not supported)

    def _init_params(self) -> None:
        profile = self.vehicle.cfg.simbridge.inner_loop
        self.params = {k: [v, t] for k, (v, t) in personality_params(self.personality, profile).items()}
        if profile == "stiff":
            self._fit_inner_loop_defaults()
        for k, v in self.options.params.items():
            if k not in self.params:
                raise ValueError(f"unknown {self.personality} parameter {k!r}; known: {', '.join(self.params)}")
            problem = param_problem(self.personality, k, float(v))
            if problem is not None:
                raise ValueError(f"--param {problem}")
            self.params[k][0] = float(v)
        self._after_ack: list = []  # messages a command asked for: sent right after its COMMAND_ACK

    def _fit_inner_loop_defaults(self) -> None:
        """A vehicle with a motor lag ([plant] motor_time_constant_s > 0, an airframe file) gets inner-loop defaults
        its lag can fly (``inner_loop.lag_limited_gains``), as a real autopilot is tuned for its frame; explicit
        ``--param`` values and PARAM_SET still win. Without a lag (the paper's plant) nothing changes."""
        names = getattr(self, "ATTITUDE_P_PARAMS", ())
        tau = float(getattr(self.model, "motor_time_constant_s", 0.0))
        if tau <= 0 or not names or not all(n in self.params for n in names + RATE_BANDWIDTH_PARAMS):
            return
        bw_rp, bw_y = (self.params[n][0] for n in RATE_BANDWIDTH_PARAMS)
        gains = InnerLoopGains(attitude_p=tuple(self.params[n][0] for n in names), rate_bandwidth=(bw_rp, bw_rp, bw_y))
        p, bw = lag_limited_gains(tau, gains)
        for n, v in zip(names, p):
            self.params[n][0] = v
        self.params[RATE_BANDWIDTH_PARAMS[0]][0], self.params[RATE_BANDWIDTH_PARAMS[1]][0] = bw[0], bw[2]

    def param(self, name: str) -> float:
        return self.params[name][0]

    # ----------------------------------------------------------------------------------------- personality hooks
    def can_arm(self) -> tuple[bool, str]:
        raise NotImplementedError

    def handle_set_mode_command(self, msg, base: int, p2: float, p3: float) -> int:
        raise NotImplementedError

    def handle_set_mode_message(self, msg) -> None:
        raise NotImplementedError

    def personality_command(self, msg, cmd: int, p: tuple) -> int:
        return M.MAV_RESULT_UNSUPPORTED

    def auto_disarm_after_s(self) -> float | None:
        """Seconds on the ground after which an armed vehicle disarms itself (None: never)."""
        return None

    # --------------------------------------------------------------------------------------------------- commands
    def _on_COMMAND_LONG(self, msg) -> None:
        if not self.for_us(msg.target_system, msg.target_component):
            self.counters["commands_other_target"] += 1
            return
        self.counters["commands"] += 1
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._reply(msg, p)

    def _on_COMMAND_INT(self, msg) -> None:
        if not self.for_us(msg.target_system, msg.target_component):
            self.counters["commands_other_target"] += 1
            return
        self.counters["commands"] += 1
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
        self._reply(msg, p)

    def _reply(self, msg, p) -> None:
        """Exactly one COMMAND_ACK per command; requested messages follow the ACK."""
        self._after_ack = []
        start = len(self.outbox)
        result = self.command(msg, msg.command, p)
        said = self.outbox[start:]  # STATUSTEXT explaining the result, mode-change HEARTBEAT: after the ACK
        del self.outbox[start:]
        self.ack(msg, msg.command, result)
        self.outbox.extend(said)
        self.outbox.extend(self._after_ack)
        self._after_ack = []

    def command(self, msg, cmd: int, p: tuple) -> int:
        """Returns the MAV_RESULT to ack (every command gets exactly one ACK)."""
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return self.cmd_arm(p)
        if cmd == M.MAV_CMD_DO_SET_MODE:
            if not finite(p[0], p[1]):
                return M.MAV_RESULT_DENIED
            return self.handle_set_mode_command(msg, int(p[0]), p[1], p[2] if math.isfinite(p[2]) else 0.0)
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self.cmd_set_message_interval(p, msg)
        if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            return self.cmd_get_message_interval(p)
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            return self.cmd_request_message(p[0])
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self.cmd_request_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        if cmd == M.MAV_CMD_GET_HOME_POSITION:
            return self.cmd_request_message(M.MAVLINK_MSG_ID_HOME_POSITION)
        return self.personality_command(msg, cmd, p)

    def _on_SET_MODE(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            self.counters["commands_other_target"] += 1
            return
        self.counters["commands"] += 1
        self.handle_set_mode_message(msg)

    # ---------------------------------------------------------------------------------------------------- arming
    def cmd_arm(self, p: tuple) -> int:
        if not math.isfinite(p[0]) or int(round(p[0])) not in (0, 1) or abs(p[0] - round(p[0])) > 1e-3:
            self.statustext(f"Unsupported ARM_DISARM param: {p[0]:.3f}", M.MAV_SEVERITY_CRITICAL)
            return M.MAV_RESULT_UNSUPPORTED
        force_code = int(round(p[1])) if math.isfinite(p[1]) else 0
        if int(round(p[0])) == 1:
            if self.armed:
                return M.MAV_RESULT_ACCEPTED
            ok, reason = self.can_arm()
            if not ok and force_code not in self.ARM_CHECK_SKIP_CODES:
                self.statustext(f"Arming denied: {reason}", M.MAV_SEVERITY_CRITICAL)
                self.log(f"arming denied: {reason}")
                return self.refuse
            self.arm()
            return M.MAV_RESULT_ACCEPTED
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        if (not self.vehicle.on_ground() and force_code != ARM_FORCE_MAGIC
                and self.custom_mode not in self.DISARM_IN_AIR_MODES):
            self.statustext("Disarming denied: not landed", M.MAV_SEVERITY_CRITICAL)
            return self.refuse
        self.disarm("external command")
        return M.MAV_RESULT_ACCEPTED

    def arm(self) -> None:
        self.armed = True
        self.took_off = not self.vehicle.on_ground()
        self.ground_since_s = None
        self.home_ned = self.vehicle.position_ned()
        self.att.reset()
        self.pos.reset()
        self.enter_behaviour(self.behaviour)
        self.statustext("Armed by external command")
        self.log("armed")

    def disarm(self, why: str) -> None:
        self.armed = False
        self.statustext(f"Disarmed by {why}")
        self.log(f"disarmed ({why})")

    # --------------------------------------------------------------------------------------------------- streams
    def cmd_set_message_interval(self, p: tuple, msg=None) -> int:
        if not finite(p[0], p[1]):
            return M.MAV_RESULT_DENIED
        mid, us = int(p[0]), p[1]
        if mid not in self.default_interval_steps:
            return M.MAV_RESULT_UNSUPPORTED
        if us > MAX_INTERVAL_US:  # longer than MESSAGE_INTERVAL can report (35 min)
            return M.MAV_RESULT_DENIED
        if us < 0:
            steps = 0
        elif us == 0:
            steps = self.default_interval_steps[mid]
        else:
            steps = max(1, int(round(us * 1e-6 / self.vehicle.dt_s)))
            rate = self.vehicle.cfg.noise.state_rate_hz  # [noise]: the autopilot's most (PX4 SITL: ~220 Hz)
            if rate > 0 and mid in STATE_STREAM_IDS:
                steps = max(steps, int(round(1.0 / rate / self.vehicle.dt_s)))  # accepted, at the rate it can give
        problem = self.stream_request_problem(msg, mid, steps)
        if problem is not None:
            self.warn_limited("stream_request", f"SET_MESSAGE_INTERVAL denied: {problem}", every_s=0.5)
            return M.MAV_RESULT_DENIED
        self.set_stream_interval(mid, steps)
        return M.MAV_RESULT_ACCEPTED

    def stream_request_problem(self, msg, mid: int, steps: int) -> str | None:
        """Why ``msg`` may not set stream ``mid`` to every ``steps`` plant steps (0: off), or None: it comes from
        another address than the target's or a peer's (the link marks those), or it would take a stream below its
        floor (STREAM_FLOORS_HZ)."""
        if getattr(msg, "_stranger", False):
            self.counters["stream_requests_denied"] += 1
            return "the streams are the target's and its peers': not changed from another address"
        floor_hz = STREAM_FLOORS_HZ.get(mid)
        if floor_hz is not None and not 0 < steps <= self.hz_to_steps(floor_hz):
            self.counters["stream_requests_denied"] += 1
            name = M.mavlink_map[mid].msgname if mid in M.mavlink_map else str(mid)
            return f"{name} may not be switched off or be slower than {floor_hz:g} Hz"
        return None

    def cmd_get_message_interval(self, p: tuple) -> int:
        if not math.isfinite(p[0]) or int(p[0]) not in self.default_interval_steps:
            return M.MAV_RESULT_UNSUPPORTED
        steps = self.interval_steps[int(p[0])]
        us = -1 if steps == 0 else min(int(round(steps * self.vehicle.dt_s * 1e6)), MAX_INTERVAL_US)
        self._after_ack.append(self.mav.message_interval_encode(int(p[0]), us))
        return M.MAV_RESULT_ACCEPTED

    def cmd_request_message(self, mid) -> int:
        if not math.isfinite(mid):
            return M.MAV_RESULT_DENIED
        name = REQUESTABLE.get(int(mid))
        if name is None:
            return M.MAV_RESULT_UNSUPPORTED
        self._after_ack.append(self.build(name))
        return M.MAV_RESULT_ACCEPTED

    def _on_REQUEST_DATA_STREAM(self, msg) -> None:
        """ArduPilot's stream groups (GCS_MAVLink_Parameters.cpp); PX4 ignores the message."""
        if not self.STREAM_GROUPS:
            self.counters["unsupported_messages"] += 1
            return
        if not self.for_us(msg.target_system, msg.target_component):
            return
        groups = list(self.STREAM_GROUPS) if msg.req_stream_id == M.MAV_DATA_STREAM_ALL else [msg.req_stream_id]
        hz = float(msg.req_message_rate) if msg.start_stop else 0.0
        for g in groups:
            for name in self.STREAM_GROUPS.get(g, ()):
                mid, steps = STREAM_IDS[name], self.hz_to_steps(hz)
                problem = self.stream_request_problem(msg, mid, steps)
                if problem is not None:  # that stream keeps its rate
                    self.warn_limited("stream_request", f"REQUEST_DATA_STREAM ignored: {problem}", every_s=0.5)
                    continue
                self.set_stream_interval(mid, steps)

    # ------------------------------------------------------------------------------------------------ parameters
    def _param_value(self, name: str) -> None:
        names = list(self.params)
        v, t = self.params[name]
        self.send(self.mav.param_value_encode(name.encode(), float(v), t, len(names), names.index(name)))

    def _on_PARAM_REQUEST_READ(self, msg) -> None:
        if not self.for_us(msg.target_system, msg.target_component):
            return
        names = list(self.params)
        name = _param_id(msg)
        if msg.param_index >= 0:
            if msg.param_index < len(names):
                self._param_value(names[msg.param_index])
            return
        if name in self.params:
            self._param_value(name)
        else:
            self.log(f"PARAM_REQUEST_READ for unknown parameter {name!r}")

    def _on_PARAM_REQUEST_LIST(self, msg) -> None:
        if not self.for_us(msg.target_system, msg.target_component):
            return
        for name in self.params:
            self._param_value(name)

    def _on_PARAM_SET(self, msg) -> None:
        if not self.for_us(msg.target_system, msg.target_component):
            return
        name = _param_id(msg)
        if name not in self.params:
            self.log(f"PARAM_SET for unknown parameter {name!r} ignored")
            return
        v = float(msg.param_value)
        if math.isfinite(v) and self.params[name][1] != M.MAV_PARAM_TYPE_REAL32:
            v = float(int(round(v)))
        problem = param_problem(self.personality, name, v)
        if problem is not None:  # refused: the unchanged value answers
            self.counters["params_rejected"] += 1
            self.warn_limited("param_rejected", f"Param refused: {problem}", every_s=0.5)
            self._param_value(name)
            return
        self.params[name][0] = v
        self.log(f"param {name} = {v:g}")
        if name in self.inner_loop_params():
            self.att = self.make_inner_loop()
        self._param_value(name)
