"""The autopilot shell: what PX4 (or ArduCopter) does on the wire around the plant.

An :class:`Autopilot` takes decoded pymavlink messages (:meth:`Autopilot.handle`), is ticked once per plant step
(:meth:`Autopilot.tick`, then :meth:`Autopilot.actuation` gives thrust and torques for the step), and queues the
messages it wants sent in :attr:`Autopilot.outbox` (pymavlink message objects; the link sends them). It does no
I/O itself, so the offboard service's tests can drive it in-process.

Two personalities share the machinery:

* :class:`PX4Autopilot` - MAV_AUTOPILOT_PX4, packed custom_mode (main << 16 | sub << 24), OFFBOARD = main 6 only
  with a live setpoint stream, COM_OF_LOSS_T -> AUTO/LOITER failsafe, refusals TEMPORARILY_REJECTED.
* :class:`ArduPilotAutopilot` - MAV_AUTOPILOT_ARDUPILOTMEGA, copter mode numbers, GUIDED_NOGPS (20) and GUIDED (4)
  take SET_ATTITUDE_TARGET, thrust per GUID_OPTIONS, GUID_TIMEOUT levels the vehicle, refusals FAILED, no streams
  until requested.

Facts and sources: ``../shared/reference/mavlink-autopilots.md``. Frames: :mod:`offboard.frames`, ``docs/frames.md``.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from offboard.mavlink.protocol import (AP_ARM_FORCE_NO_CHECKS, ARM_FORCE_MAGIC, EARTH_RADIUS_M, GUARDED_MESSAGE_IDS,
                                       GUID_OPTIONS_THRUST, PX4_AUTO_SUB, AttitudeMask, CopterMode, M, PX4Main,
                                       PX4Mode)
from offboard.mavlink.protocol import px4_pack as px4_custom_mode
from offboard.model import frames

from .inner_loop import AttitudeRateController, PositionHold, level_quaternion_ned
from .options import DEFAULT_PARAMS, DEFAULT_RATES_HZ, STREAM_IDS, BridgeOptions
from .vehicle import SimVehicle

__all__ = ["Setpoint", "Autopilot", "PX4Autopilot", "ArduPilotAutopilot", "make_autopilot", "px4_custom_mode",
           "PX4_MODES", "COPTER_MODES", "GUARDED_MESSAGE_IDS"]

STREAM_NAMES = {v: k for k, v in STREAM_IDS.items()}

# ---------------------------------------------------------------------------------------------------------- modes
# (the tables are the shared wire layer's: offboard.mavlink.protocol)
PX4_MAIN = {m.name: int(m) for m in PX4Main}
PX4_MODES = {m.name: int(m) for m in PX4Mode}
PX4_MODE_NAMES = {v: k for k, v in PX4_MODES.items()}
COPTER_MODES = {m.name: int(m) for m in CopterMode}
COPTER_MODE_NAMES = {v: k for k, v in COPTER_MODES.items()}

# what a mode does in the sim, independent of personality
B_IDLE, B_OFFBOARD, B_HOLD, B_LAND, B_TAKEOFF, B_RTL, B_TERMINATE, B_LEVEL_ZERO_THRUST = (
    "idle", "offboard", "hold", "land", "takeoff", "rtl", "terminate", "level-zero-thrust")

# OURS: the attitude loop runs every 4th plant step (250 Hz, PX4's usual attitude-estimate rate); the rate loop
# runs every step (1 kHz). A new attitude setpoint is acted on at once.
ATTITUDE_LOOP_DIVIDER = 4

MAGIC_FORCE = ARM_FORCE_MAGIC
AP_MAGIC_FORCE_ARM = AP_ARM_FORCE_NO_CHECKS

T_ATT_IGNORE, T_THR_IGNORE, T_THRUST_BODY = (int(AttitudeMask.ATTITUDE_IGNORE), int(AttitudeMask.THROTTLE_IGNORE),
                                             int(AttitudeMask.THRUST_BODY_SET))


@dataclass
class Setpoint:
    """A validated offboard setpoint. ``kind``: 'attitude' (q + thrust), 'rates' (FRD body rates + thrust) or
    'actuator' (normalised torques FRD -1..1 + thrust 0..1). ``thrust`` is the normalised 0..1 value as received
    (after clamping); what it means (thrust or climb rate) is the personality's business."""

    kind: str
    t_s: float
    type_mask: int = 0
    q: tuple = (1.0, 0.0, 0.0, 0.0)
    rates_frd: np.ndarray = field(default_factory=lambda: np.zeros(3))
    thrust: float = 0.0
    torque_norm_frd: np.ndarray = field(default_factory=lambda: np.zeros(3))


def _finite(*values) -> bool:
    return all(math.isfinite(v) for v in values)


class Autopilot:
    """Shared machinery. Subclasses supply the personality (modes, refusals, thrust meaning)."""

    personality = "base"
    autopilot_type = M.MAV_AUTOPILOT_GENERIC
    refuse = M.MAV_RESULT_TEMPORARILY_REJECTED

    def __init__(self, vehicle: SimVehicle, options: BridgeOptions, encoder=None, log=None):
        self.vehicle = vehicle
        self.options = options
        self.mav = encoder if encoder is not None else M.MAVLink(None, options.sysid, options.compid)
        self.sysid, self.compid = options.sysid, options.compid
        self._log = log or (lambda text: print(f"simbridge: {text}", file=sys.stderr, flush=True))
        self.outbox: list = []
        m = vehicle.params
        self.model = m
        self.pos = PositionHold(m.mass_kg, m.gravity_m_s2, m.thrust_max_N)
        self.params = {k: [v, t] for k, (v, t) in DEFAULT_PARAMS[self.personality].items()}
        for k, v in options.params.items():
            if k not in self.params:
                raise ValueError(f"unknown {self.personality} parameter {k!r}; known: {', '.join(self.params)}")
            self.params[k][0] = float(v)
        self.att = self._make_inner_loop()
        rates = dict(DEFAULT_RATES_HZ[self.personality])
        for k, v in options.rates_hz.items():
            if k not in rates:
                raise ValueError(f"unknown stream {k!r}; known: {', '.join(rates)}")
            rates[k] = float(v)
        self.default_interval_steps = {STREAM_IDS[k]: self._hz_to_steps(v) for k, v in rates.items()}
        self.interval_steps = dict(self.default_interval_steps)
        # state
        self.armed = False
        self.armed_at_s = 0.0
        self.took_off = False
        self.ground_since_s: float | None = None
        self.failsafe = False
        self.custom_mode = 0
        self.behaviour = B_IDLE
        self.setpoint: Setpoint | None = None
        self.last_setpoint_s: float | None = None
        self.hold_target: np.ndarray | None = None
        self.hold_yaw = 0.0
        self.home_ned = vehicle.position_ned()
        self.last_q_sp = tuple(vehicle.quaternion_ned())
        self.last_rate_sp = np.zeros(3)
        self._att_rate_sp = np.zeros(3)
        self.last_thrust_norm = 0.0
        self.last_type_mask = 0
        self.last_torque_norm = np.zeros(3)
        self.counters = {
            "messages": 0, "commands": 0, "commands_other_target": 0, "setpoints_accepted": 0,
            "setpoints_clamped": 0, "setpoints_rejected_nonfinite": 0, "setpoints_rejected_invalid": 0,
            "setpoints_other_target": 0, "setpoints_ignored_mode": 0, "unsupported_messages": 0,
            "failsafe_offboard_loss": 0, "guided_timeouts": 0,
        }
        self._after_ack: list = []
        self._setpoint_ticked = False  # a valid setpoint arrived in the last handle() (lockstep uses it)
        self._last_warn = {}

    # ------------------------------------------------------------------------------------------------- utilities
    def _hz_to_steps(self, hz: float) -> int:
        if not hz > 0:
            return 0
        return max(1, int(round(1.0 / (hz * self.vehicle.dt_s))))

    def param(self, name: str) -> float:
        return self.params[name][0]

    def checked_quaternion(self, msg, tolerance: float):
        """msg.q as a tuple if finite and of unit length within ``tolerance``; else counted, said, and None."""
        q = tuple(float(c) for c in msg.q)
        if not _finite(*q):
            self.reject("setpoints_rejected_nonfinite", "non-finite quaternion")
            return None
        n = math.sqrt(sum(c * c for c in q))
        if abs(n - 1.0) > tolerance:
            self.reject("setpoints_rejected_invalid", f"quaternion not unit length ({n:.4f})")
            return None
        return q

    INNER_LOOP_PARAMS = {"px4": ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P"),
                         "ardupilot": ("ATC_ANG_RLL_P", "ATC_ANG_PIT_P", "ATC_ANG_YAW_P")}
    RATE_LIMIT_PARAMS = {"px4": ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX"),
                         "ardupilot": ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX")}

    def _make_inner_loop(self) -> AttitudeRateController:
        """The attitude/rate controller with the gains of the current parameters."""
        import dataclasses

        from .inner_loop import InnerLoopGains

        names = self.INNER_LOOP_PARAMS.get(self.personality)
        g = InnerLoopGains()
        if names and all(n in self.params for n in names):
            bw_rp, bw_y = self.param("SIM_RATE_BW_RP"), self.param("SIM_RATE_BW_Y")
            g = dataclasses.replace(g, attitude_p=tuple(self.param(n) for n in names),
                                    rate_bandwidth=(bw_rp, bw_rp, bw_y),
                                    rate_max_rad_s=tuple(math.radians(self.param(n))
                                                         for n in self.RATE_LIMIT_PARAMS[self.personality]))
        return AttitudeRateController(self.model.inertia_kg_m2, self.model.torque_max_N_m, g)

    @property
    def t(self) -> float:
        return self.vehicle.t_s

    def log(self, text: str) -> None:
        self._log(text)

    def warn_limited(self, key: str, text: str, every_s: float = 2.0, statustext: bool = True) -> None:
        """Log (and STATUSTEXT) an event at most once per ``every_s`` of wall time per key."""
        now = time.monotonic()
        if now - self._last_warn.get(key, -1e9) >= every_s:
            self._last_warn[key] = now
            self.log(text)
            if statustext:
                self.statustext(text, M.MAV_SEVERITY_WARNING)

    def send(self, msg) -> None:
        self.outbox.append(msg)

    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        self.send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def ack(self, msg, command: int, result: int) -> None:
        self.send(self.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def for_us(self, target_system: int, target_component: int | None) -> bool:
        if target_system not in (0, self.sysid):
            return False
        return target_component is None or target_component in (0, self.compid)

    # ----------------------------------------------------------------------------------------- personality hooks
    def mode_name(self) -> str:
        raise NotImplementedError

    def base_mode(self) -> int:
        raise NotImplementedError

    def system_status(self) -> int:
        raise NotImplementedError

    def offboard_active(self) -> bool:
        """True while setpoints steer the vehicle."""
        return self.behaviour == B_OFFBOARD

    def can_arm(self) -> tuple[bool, str]:
        raise NotImplementedError

    def handle_set_mode_command(self, msg, base: int, p2: float, p3: float) -> int:
        raise NotImplementedError

    def accept_setpoint_now(self) -> bool:
        """Whether a setpoint received now is kept (PX4 keeps all as proof of life; AP only in guided)."""
        return True

    def thrust_newtons(self, sp: Setpoint) -> float:
        return sp.thrust * self.model.thrust_max_N

    def signal_present(self) -> bool:
        raise NotImplementedError

    # ---------------------------------------------------------------------------------------------- messages in
    def handle(self, msg) -> bool:
        """Process one decoded message. Returns True if it was a valid setpoint (lockstep advances on these)."""
        self._setpoint_ticked = False
        self.counters["messages"] += 1
        name = msg.get_type()
        fn = getattr(self, "_on_" + name, None)
        if fn is None:
            if name not in ("HEARTBEAT", "BAD_DATA", "RADIO_STATUS", "SYSTEM_TIME", "PING"):
                self.counters["unsupported_messages"] += 1
            return False
        fn(msg)
        return self._setpoint_ticked

    # commands
    def _on_COMMAND_LONG(self, msg) -> None:
        if not self.for_us(msg.target_system, msg.target_component):
            self.counters["commands_other_target"] += 1
            return
        self.counters["commands"] += 1
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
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

    def _on_COMMAND_INT(self, msg) -> None:
        if not self.for_us(msg.target_system, msg.target_component):
            self.counters["commands_other_target"] += 1
            return
        self.counters["commands"] += 1
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
        self._reply(msg, p)

    def command(self, msg, cmd: int, p: tuple) -> int:
        """Returns the MAV_RESULT to ack (every command gets exactly one ACK)."""
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return self.cmd_arm(p)
        if cmd == M.MAV_CMD_DO_SET_MODE:
            if not _finite(p[0], p[1]):
                return M.MAV_RESULT_DENIED
            return self.handle_set_mode_command(msg, int(p[0]), p[1], p[2] if math.isfinite(p[2]) else 0.0)
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self.cmd_set_message_interval(p)
        if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            return self.cmd_get_message_interval(p)
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            return self.cmd_request_message(p[0], p[1])
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return self.cmd_request_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0)
        if cmd == M.MAV_CMD_GET_HOME_POSITION:
            return self.cmd_request_message(M.MAVLINK_MSG_ID_HOME_POSITION, 0)
        return self.personality_command(msg, cmd, p)

    def personality_command(self, msg, cmd: int, p: tuple) -> int:
        return M.MAV_RESULT_UNSUPPORTED

    def cmd_arm(self, p: tuple) -> int:
        if not math.isfinite(p[0]) or int(round(p[0])) not in (0, 1) or abs(p[0] - round(p[0])) > 1e-3:
            self.statustext(f"Unsupported ARM_DISARM param: {p[0]:.3f}", M.MAV_SEVERITY_CRITICAL)
            return M.MAV_RESULT_UNSUPPORTED
        force_code = int(round(p[1])) if math.isfinite(p[1]) else 0
        if int(round(p[0])) == 1:
            if self.armed:
                return M.MAV_RESULT_ACCEPTED
            ok, reason = self.can_arm()
            if not ok and not self.force_skips_arm_checks(force_code):
                self.statustext(f"Arming denied: {reason}", M.MAV_SEVERITY_CRITICAL)
                self.log(f"arming denied: {reason}")
                return self.refuse
            self.arm()
            return M.MAV_RESULT_ACCEPTED
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not self.vehicle.on_ground() and force_code != MAGIC_FORCE and not self.disarm_in_air_allowed():
            self.statustext("Disarming denied: not landed", M.MAV_SEVERITY_CRITICAL)
            return self.refuse
        self.disarm("external command")
        return M.MAV_RESULT_ACCEPTED

    def force_skips_arm_checks(self, code: int) -> bool:
        return False

    def disarm_in_air_allowed(self) -> bool:
        return False

    def arm(self) -> None:
        self.armed = True
        self.armed_at_s = self.t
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

    def cmd_set_message_interval(self, p: tuple) -> int:
        if not _finite(p[0], p[1]):
            return M.MAV_RESULT_DENIED
        mid, us = int(p[0]), p[1]
        if mid not in self.default_interval_steps:
            return M.MAV_RESULT_UNSUPPORTED
        if us < 0:
            self.interval_steps[mid] = 0
        elif us == 0:
            self.interval_steps[mid] = self.default_interval_steps[mid]
        else:
            self.interval_steps[mid] = max(1, int(round(us * 1e-6 / self.vehicle.dt_s)))
        return M.MAV_RESULT_ACCEPTED

    def cmd_get_message_interval(self, p: tuple) -> int:
        if not math.isfinite(p[0]) or int(p[0]) not in self.default_interval_steps:
            return M.MAV_RESULT_UNSUPPORTED
        steps = self.interval_steps[int(p[0])]
        us = -1 if steps == 0 else int(round(steps * self.vehicle.dt_s * 1e6))
        self._after_ack.append(self.mav.message_interval_encode(int(p[0]), us))
        return M.MAV_RESULT_ACCEPTED

    def cmd_request_message(self, mid, p2) -> int:
        if not math.isfinite(mid):
            return M.MAV_RESULT_DENIED
        mid = int(mid)
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._after_ack.append(self.build_autopilot_version())
        elif mid in STREAM_NAMES:
            self._after_ack.append(self.build(STREAM_NAMES[mid]))
        else:
            return M.MAV_RESULT_UNSUPPORTED
        return M.MAV_RESULT_ACCEPTED

    def _on_SET_MODE(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            self.counters["commands_other_target"] += 1
            return
        self.counters["commands"] += 1
        self.handle_set_mode_message(msg)

    def handle_set_mode_message(self, msg) -> None:
        raise NotImplementedError

    # timesync, params, streams
    def _on_TIMESYNC(self, msg) -> None:
        if msg.tc1 == 0:  # a request: answer with our clock (sim time, ns) and the request's ts1
            self.send(self.mav.timesync_encode(self.vehicle.time_boot_us * 1000, msg.ts1))

    def _param_value(self, name: str) -> None:
        names = list(self.params)
        v, t = self.params[name]
        self.send(self.mav.param_value_encode(name.encode(), float(v), t, len(names), names.index(name)))

    def _on_PARAM_REQUEST_READ(self, msg) -> None:
        if not self.for_us(msg.target_system, msg.target_component):
            return
        names = list(self.params)
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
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
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode("ascii", "replace")
        if name not in self.params:
            self.log(f"PARAM_SET for unknown parameter {name!r} ignored")
            return
        v = float(msg.param_value)
        if not math.isfinite(v):
            self.warn_limited("param_nan", f"PARAM_SET {name}: non-finite value ignored")
            self._param_value(name)
            return
        if self.params[name][1] != M.MAV_PARAM_TYPE_REAL32:
            v = float(int(round(v)))
        self.params[name][0] = v
        self.log(f"param {name} = {v:g}")
        if (name in self.INNER_LOOP_PARAMS.get(self.personality, ()) or name.startswith("SIM_RATE_BW")
                or name in self.RATE_LIMIT_PARAMS.get(self.personality, ())):
            self.att = self._make_inner_loop()
        self._param_value(name)

    def _on_REQUEST_DATA_STREAM(self, msg) -> None:
        self.counters["unsupported_messages"] += 1  # PX4 ignores it; ArduPilot overrides

    # setpoints
    def _on_SET_ATTITUDE_TARGET(self, msg) -> None:
        if not self.for_us(msg.target_system, msg.target_component):
            self.counters["setpoints_other_target"] += 1
            return
        if not self.accept_setpoint_now():
            self.counters["setpoints_ignored_mode"] += 1
            return
        sp = self.parse_attitude_target(msg)
        if sp is not None:
            self.accept_setpoint(sp)

    def _on_SET_ACTUATOR_CONTROL_TARGET(self, msg) -> None:
        self.counters["unsupported_messages"] += 1  # PX4 personality overrides

    def reject(self, counter: str, why: str) -> None:
        self.counters[counter] += 1
        self.warn_limited(counter, f"setpoint rejected: {why}")

    def parse_attitude_target(self, msg) -> Setpoint | None:
        raise NotImplementedError

    def accept_setpoint(self, sp: Setpoint) -> None:
        self.setpoint = sp
        self.last_setpoint_s = self.t
        self.counters["setpoints_accepted"] += 1
        self._setpoint_ticked = True

    def clamp(self, value: float, lo: float, hi: float) -> float:
        if value < lo or value > hi:
            self.counters["setpoints_clamped"] += 1
            return min(max(value, lo), hi)
        return value

    # ---------------------------------------------------------------------------------------------- behaviours
    def enter_behaviour(self, b: str) -> None:
        """Set what the vehicle does; (re)captures hold targets at the current state."""
        x = self.vehicle.x
        self.behaviour = b
        if b in (B_HOLD, B_LAND, B_RTL, B_TAKEOFF):
            self.hold_target = x[0:3].copy()
            self.hold_yaw = float(x[8])
            self.pos.reset()
            if b == B_TAKEOFF:
                home_up = frames.ned_to_enu(self.home_ned)
                self.hold_target[2] = home_up[2] + self.takeoff_altitude()
        if b == B_OFFBOARD:
            self.att.reset()

    def takeoff_altitude(self) -> float:
        return 2.5

    def land_speed(self) -> float:
        return 0.7

    def tick(self) -> None:
        """Once per plant step, before :meth:`actuation`: liveness, failsafes, auto-disarm, mode progress."""
        self.check_liveness()
        v = self.vehicle
        on_ground = v.on_ground()
        if self.armed:
            if not on_ground and v.x[2] > 0.05:
                self.took_off = True
            if on_ground:
                if self.ground_since_s is None:
                    self.ground_since_s = self.t
                limit = self.auto_disarm_after_s()
                if limit is not None and limit > 0 and self.t - self.ground_since_s >= limit:
                    self.disarm("auto disarm: landed" if self.took_off else "auto disarm: no takeoff")
            else:
                self.ground_since_s = None
        self.progress_behaviour(on_ground)

    def auto_disarm_after_s(self) -> float | None:
        return None

    def check_liveness(self) -> None:
        pass

    def progress_behaviour(self, on_ground: bool) -> None:
        pass

    def actuation(self) -> tuple[float, np.ndarray]:
        """Thrust (N) and paper torques (N m) for this step. Never non-finite (the plant saturates them too)."""
        v = self.vehicle
        x = v.x
        dt = v.dt_s
        zero = (0.0, np.zeros(3))
        if not self.armed or self.behaviour in (B_TERMINATE,):
            self.last_thrust_norm = 0.0
            self.att.reset()
            return zero
        on_ground = v.on_ground()
        b = self.behaviour
        if b == B_OFFBOARD:
            out = self.offboard_actuation(on_ground)
            if out is not None:
                return self._finite_or_zero(*out)
            b = B_HOLD
        if b == B_LEVEL_ZERO_THRUST:
            return self._finite_or_zero(*self.attitude_control(level_quaternion_ned(v.yaw_ned()), 0.0, on_ground))
        if b == B_IDLE or (on_ground and b in (B_HOLD, B_LAND, B_RTL)):
            # landed (or a mode that does not fly): motors at idle, no lift
            self.last_thrust_norm = 0.0
            self.att.reset()
            self.last_q_sp = tuple(v.quaternion_ned())
            return zero
        # position-controlled autopilot modes
        target = self.hold_target if self.hold_target is not None else x[0:3]
        vz_sp = None
        p_sp = target
        if b == B_LAND:
            vz_sp = -self.land_speed()
        elif b == B_RTL:
            home_up = frames.ned_to_enu(self.home_ned)
            p_sp = np.array([home_up[0], home_up[1], target[2]])
        thrust_N, euler_d = self.pos.update(x, p_sp, self.hold_yaw, dt, vz_sp=vz_sp)
        q_sp = tuple(frames.paper_euler_to_ned_quaternion(euler_d))
        return self._finite_or_zero(*self.attitude_control(q_sp, thrust_N, on_ground))

    def _finite_or_zero(self, thrust_N, torque):
        if not math.isfinite(thrust_N) or not np.all(np.isfinite(torque)):
            self.warn_limited("nonfinite_actuation", "internal: non-finite actuation replaced by zero")
            return 0.0, np.zeros(3)
        return thrust_N, torque

    def attitude_control(self, q_sp, thrust_N: float, on_ground: bool, yaw_rate_ff: float = 0.0):
        """Attitude loop at 1/ATTITUDE_LOOP_DIVIDER of the step rate (PX4: attitude at the estimator rate, rates at
        the gyro rate), rate loop every step."""
        x = self.vehicle.x
        if self.vehicle.steps % ATTITUDE_LOOP_DIVIDER == 0 or self.last_type_mask != 0:
            q = self.vehicle.quaternion_ned()
            self._att_rate_sp = self.att.attitude_to_rates(q, q_sp, yaw_rate_ff)
        rate_sp = self._att_rate_sp
        torque = self.att.rates_to_torque(x[6:9], x[9:12], rate_sp, self.vehicle.dt_s, landed=on_ground)
        self.last_q_sp, self.last_rate_sp = tuple(q_sp), rate_sp
        self.last_thrust_norm = thrust_N / self.model.thrust_max_N
        self.last_type_mask = 0
        return thrust_N, torque

    def rate_control(self, rates_frd, thrust_N: float, on_ground: bool):
        x = self.vehicle.x
        torque = self.att.rates_to_torque(x[6:9], x[9:12], rates_frd, self.vehicle.dt_s, landed=on_ground)
        self.last_rate_sp = self.att.last_rate_sp_frd
        self.last_q_sp = tuple(self.vehicle.quaternion_ned())
        self.last_thrust_norm = thrust_N / self.model.thrust_max_N
        self.last_type_mask = T_ATT_IGNORE
        return thrust_N, torque

    def offboard_actuation(self, on_ground: bool):
        sp = self.setpoint
        if sp is None:
            return None
        thrust_N = self.thrust_newtons(sp)
        if sp.kind == "attitude":
            return self.attitude_control(sp.q, thrust_N, on_ground)
        if sp.kind == "rates":
            return self.rate_control(sp.rates_frd, thrust_N, on_ground)
        if sp.kind == "actuator":
            # group 0 controls are FRD-signed roll/pitch/yaw; the paper's channels are FLU (docs/frames.md)
            torque = frames.frd_to_flu(sp.torque_norm_frd) * self.model.torque_max_N_m
            self.last_torque_norm = sp.torque_norm_frd.copy()
            self.last_thrust_norm = sp.thrust
            self.last_q_sp = tuple(self.vehicle.quaternion_ned())
            self.last_rate_sp = np.zeros(3)
            self.last_type_mask = T_ATT_IGNORE | 7
            return thrust_N, torque
        return None

    # ------------------------------------------------------------------------------------------------ messages out
    def landed_state(self) -> int:
        if self.vehicle.on_ground():
            return M.MAV_LANDED_STATE_ON_GROUND
        if self.behaviour == B_TAKEOFF:
            return M.MAV_LANDED_STATE_TAKEOFF
        if self.behaviour == B_LAND:
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    def heartbeat(self):
        return self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, self.autopilot_type, self.base_mode(),
                                         self.custom_mode, self.system_status(), 3)

    SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
               | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_VISION_POSITION
               | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
               | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
               | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
               | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_PREARM_CHECK)

    def sys_status(self):
        health = self.SENSORS
        if not self.can_arm()[0]:
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        errors = min(self.counters.get("bad_datagrams", 0), 65535)
        return self.mav.sys_status_encode(self.SENSORS, self.SENSORS, health, 100, 16200, -1, -1, 0, errors,
                                          0, 0, 0, 0)

    def build(self, name: str):
        v = self.vehicle
        tb = v.time_boot_ms
        if name == "HEARTBEAT":
            return self.heartbeat()
        if name == "ATTITUDE":
            r, p, y = v.euler_ned()
            w = v.body_rates_frd()
            return self.mav.attitude_encode(tb, r, p, y, w[0], w[1], w[2])
        if name == "ATTITUDE_QUATERNION":
            q = v.quaternion_ned()
            w = v.body_rates_frd()
            return self.mav.attitude_quaternion_encode(tb, q[0], q[1], q[2], q[3], w[0], w[1], w[2], [0, 0, 0, 0])
        if name == "LOCAL_POSITION_NED":
            p, vel = v.position_ned(), v.velocity_ned()
            return self.mav.local_position_ned_encode(tb, p[0], p[1], p[2], vel[0], vel[1], vel[2])
        if name == "ATTITUDE_TARGET":
            r = self.last_rate_sp
            return self.mav.attitude_target_encode(tb, self.last_type_mask, list(self.last_q_sp), r[0], r[1], r[2],
                                                   max(0.0, min(1.0, self.last_thrust_norm)))
        if name == "ACTUATOR_CONTROL_TARGET":
            c = [float(self.last_torque_norm[0]), float(self.last_torque_norm[1]), float(self.last_torque_norm[2]),
                 float(self.last_thrust_norm), 0.0, 0.0, 0.0, 0.0]
            return self.mav.actuator_control_target_encode(v.time_boot_us, 0, c)
        if name == "SYS_STATUS":
            return self.sys_status()
        if name == "EXTENDED_SYS_STATE":
            return self.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, self.landed_state())
        if name == "SYSTEM_TIME":
            return self.mav.system_time_encode(int(time.time() * 1e6), tb)
        if name == "HOME_POSITION":
            return self.build_home_position()
        raise KeyError(name)

    def build_home_position(self):
        o = self.options
        n, e, d = (float(c) for c in self.home_ned)
        r_earth = EARTH_RADIUS_M
        lat = o.origin_lat_deg + math.degrees(n / r_earth)
        lon = o.origin_lon_deg + math.degrees(e / (r_earth * math.cos(math.radians(o.origin_lat_deg))))
        alt = o.origin_alt_m - d
        return self.mav.home_position_encode(int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
                                             n, e, d, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self.vehicle.time_boot_us)

    def sw_version(self) -> int:
        return 0

    def capabilities(self) -> int:
        return (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)

    def build_autopilot_version(self):
        custom = list(b"simbrdg\0")
        return self.mav.autopilot_version_encode(self.capabilities(), self.sw_version(), 0, 0, 0, custom, custom,
                                                 custom, 0, 0, 0x5353_4E4E_0000_0000 | self.sysid)

    def due_streams(self, step: int, exclude=()) -> list:
        """Messages whose interval divides ``step`` (sim-time scheduling), except the ``exclude`` ids."""
        out = []
        for mid, n in self.interval_steps.items():
            if n and step % n == 0 and mid not in exclude:
                out.append(self.build(STREAM_NAMES[mid]))
        return out


# ====================================================================================================== PX4


class PX4Autopilot(Autopilot):
    """PX4 on the wire. Boots in AUTO/LOITER (Hold), disarmed, STANDBY."""

    personality = "px4"
    autopilot_type = M.MAV_AUTOPILOT_PX4
    refuse = M.MAV_RESULT_TEMPORARILY_REJECTED

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.custom_mode = PX4_MODES["AUTO_LOITER"]
        self.behaviour = B_HOLD

    def mode_name(self) -> str:
        return PX4_MODE_NAMES.get(self.custom_mode, hex(self.custom_mode))

    def takeoff_altitude(self) -> float:
        return self.param("MIS_TAKEOFF_ALT")

    def land_speed(self) -> float:
        return self.param("MPC_LAND_SPEED")

    def base_mode(self) -> int:
        bm = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.armed:
            bm |= M.MAV_MODE_FLAG_SAFETY_ARMED
        main = (self.custom_mode >> 16) & 0xFF
        if main == PX4_MAIN["AUTO"]:
            bm |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        elif main == PX4_MAIN["OFFBOARD"]:
            if self.setpoint is not None and self.setpoint.kind == "attitude":
                bm |= M.MAV_MODE_FLAG_STABILIZE_ENABLED  # attitude control on; rates/actuator only: not
        return bm

    def system_status(self) -> int:
        if self.custom_mode == PX4_MODES["TERMINATION"]:
            return M.MAV_STATE_FLIGHT_TERMINATION
        if not self.armed:
            return M.MAV_STATE_STANDBY
        return M.MAV_STATE_CRITICAL if self.failsafe else M.MAV_STATE_ACTIVE

    def signal_present(self) -> bool:
        """offboardCheck.cpp: a setpoint arrived within COM_OF_LOSS_T (local position is always valid here)."""
        return self.last_setpoint_s is not None and self.t - self.last_setpoint_s < self.param("COM_OF_LOSS_T")

    def can_arm(self) -> tuple[bool, str]:
        mode = self.mode_name()
        if mode in ("AUTO_LAND", "AUTO_RTL", "TERMINATION"):
            return False, f"{mode} mode prevents arming"
        if mode == "OFFBOARD" and not self.signal_present():
            return False, "no offboard signal"
        return True, ""

    def auto_disarm_after_s(self):
        return self.param("COM_DISARM_LAND") if self.took_off else self.param("COM_DISARM_PRFLT")

    def set_px4_mode(self, cm: int, reason: str = "", failsafe: bool = False) -> None:
        if cm == self.custom_mode:
            return
        prev = self.mode_name()
        self.custom_mode = cm
        self.failsafe = failsafe
        name = self.mode_name()
        b = {"OFFBOARD": B_OFFBOARD, "AUTO_LOITER": B_HOLD, "AUTO_LAND": B_LAND, "AUTO_TAKEOFF": B_TAKEOFF,
             "AUTO_RTL": B_RTL, "TERMINATION": B_TERMINATE}.get(name, B_HOLD)
        self.enter_behaviour(b)
        if b == B_OFFBOARD:
            self.vehicle.start_scenario()
        self.log(f"mode {prev} -> {name}{' (' + reason + ')' if reason else ''}")
        self.send(self.heartbeat())  # announce the change now, not at the next 1 Hz beat

    def handle_set_mode_command(self, msg, base: int, p2: float, p3: float) -> int:
        """Commander.cpp VEHICLE_CMD_DO_SET_MODE."""
        main, sub = int(p2), int(p3)
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            # "use base mode": AUTO -> mission, MANUAL_INPUT -> manual modes; none of which simbridge can fly
            if base & (M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED):
                self.statustext("Switching mode is currently not possible", M.MAV_SEVERITY_CRITICAL)
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            return M.MAV_RESULT_ACCEPTED  # PX4: nothing requested, nothing changed, ACCEPTED
        if main == PX4_MAIN["OFFBOARD"]:
            if not self.signal_present():
                self.statustext("Switching to Offboard is currently not possible", M.MAV_SEVERITY_CRITICAL)
                self.statustext("No offboard signal", M.MAV_SEVERITY_CRITICAL)
                self.log("OFFBOARD refused: no setpoint stream")
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            self.set_px4_mode(PX4_MODES["OFFBOARD"], "command")
            return M.MAV_RESULT_ACCEPTED
        if main == PX4_MAIN["AUTO"]:
            if sub == 0:
                sub = PX4_AUTO_SUB["MISSION"]
            if sub in (PX4_AUTO_SUB["LOITER"], PX4_AUTO_SUB["LAND"], PX4_AUTO_SUB["TAKEOFF"], PX4_AUTO_SUB["RTL"]):
                self.set_px4_mode(px4_custom_mode(4, sub), "command")
                return M.MAV_RESULT_ACCEPTED
            if sub in (PX4_AUTO_SUB["MISSION"], PX4_AUTO_SUB["FOLLOW_TARGET"], PX4_AUTO_SUB["PRECLAND"],
                       PX4_AUTO_SUB["READY"]):
                self.statustext("Switching to this mode is currently not possible", M.MAV_SEVERITY_CRITICAL)
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            self.statustext("Unsupported auto mode", M.MAV_SEVERITY_CRITICAL)
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if main in (PX4_MAIN["MANUAL"], PX4_MAIN["ALTCTL"], PX4_MAIN["POSCTL"], PX4_MAIN["ACRO"],
                    PX4_MAIN["STABILIZED"]):
            self.statustext("Switching mode is currently not possible", M.MAV_SEVERITY_CRITICAL)
            self.statustext("No manual control input", M.MAV_SEVERITY_CRITICAL)
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        # unknown main mode: Commander leaves desired_nav_state unset -> no change, ACCEPTED
        return M.MAV_RESULT_ACCEPTED

    def handle_set_mode_message(self, msg) -> None:
        """mavlink_receiver.cpp: unpacks SET_MODE into a DO_SET_MODE; sends no ACK of its own."""
        cm = msg.custom_mode
        self.handle_set_mode_command(msg, msg.base_mode, float((cm >> 16) & 0xFF), float((cm >> 24) & 0xFF))

    def personality_command(self, msg, cmd: int, p: tuple) -> int:
        if cmd == M.MAV_CMD_NAV_LAND:
            self.set_px4_mode(PX4_MODES["AUTO_LAND"], "command")
            self.statustext("Landing at current position")
            return M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            self.set_px4_mode(PX4_MODES["AUTO_TAKEOFF"], "command")
            return M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.set_px4_mode(PX4_MODES["AUTO_RTL"], "command")
            self.statustext("Returning to launch")
            return M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_DO_SET_HOME:
            if p[0] > 0.5:
                self.home_ned = self.vehicle.position_ned()
                return M.MAV_RESULT_ACCEPTED
            return M.MAV_RESULT_DENIED if not _finite(p[4], p[5], p[6]) else self._set_home_global(p[4], p[5], p[6])
        if cmd == M.MAV_CMD_DO_FLIGHTTERMINATION:
            if not (math.isfinite(p[0]) and p[0] > 0.5) or not self.armed:
                return M.MAV_RESULT_DENIED
            self.set_px4_mode(PX4_MODES["TERMINATION"], "command")
            self.statustext("Flight termination active", M.MAV_SEVERITY_EMERGENCY)
            return M.MAV_RESULT_ACCEPTED
        return M.MAV_RESULT_UNSUPPORTED

    def _set_home_global(self, lat, lon, alt) -> int:
        o = self.options
        r = EARTH_RADIUS_M
        n = math.radians(lat - o.origin_lat_deg) * r
        e = math.radians(lon - o.origin_lon_deg) * r * math.cos(math.radians(o.origin_lat_deg))
        self.home_ned = np.array([n, e, o.origin_alt_m - alt])
        return M.MAV_RESULT_ACCEPTED

    def check_liveness(self) -> None:
        if self.custom_mode == PX4_MODES["OFFBOARD"] and not self.signal_present():
            self.counters["failsafe_offboard_loss"] += 1
            self.set_px4_mode(PX4_MODES["AUTO_LOITER"], "offboard signal lost", failsafe=True)
            self.statustext("Failsafe activated: offboard signal lost", M.MAV_SEVERITY_CRITICAL)
            self.statustext("Switching to Hold", M.MAV_SEVERITY_INFO)

    def progress_behaviour(self, on_ground: bool) -> None:
        if self.behaviour == B_TAKEOFF and self.armed and self.hold_target is not None:
            if abs(self.vehicle.x[2] - self.hold_target[2]) < 0.1:
                target = self.hold_target.copy()
                self.set_px4_mode(PX4_MODES["AUTO_LOITER"], "takeoff complete")
                self.hold_target = target  # hold at the takeoff altitude, not where the climb was when it ended
        elif self.behaviour == B_RTL and self.armed and self.hold_target is not None:
            home_up = frames.ned_to_enu(self.home_ned)
            if math.hypot(self.vehicle.x[0] - home_up[0], self.vehicle.x[1] - home_up[1]) < 0.5:
                self.behaviour = B_LAND  # RTL's land phase, still reported as AUTO/RTL
        elif self.behaviour == B_TAKEOFF and not self.armed:
            pass

    def sw_version(self) -> int:
        # OURS: v1.13.3 (release): the last PX4 line that still took SET_ACTUATOR_CONTROL_TARGET, which simbridge does
        return (1 << 24) | (13 << 16) | (3 << 8) | 255

    def capabilities(self) -> int:
        return super().capabilities() | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE

    def parse_attitude_target(self, msg) -> Setpoint | None:
        """mavlink_receiver.cpp handle_message_set_attitude_target, multicopter branch."""
        tm = msg.type_mask
        att = not tm & T_ATT_IGNORE
        rates = not tm & 1 and not tm & 2  # roll and pitch rates given; yaw may be NaN
        if not att and not rates:
            self.reject("setpoints_rejected_invalid", f"type_mask {tm}: neither attitude nor rates")
            return None
        if tm & T_THRUST_BODY:
            tb = msg.thrust_body
            if not _finite(*tb):
                self.reject("setpoints_rejected_nonfinite", "non-finite thrust_body")
                return None
            thrust = self.clamp(-float(tb[2]), 0.0, 1.0)
        elif tm & T_THR_IGNORE:
            thrust = self.setpoint.thrust if self.setpoint is not None else 0.0
        else:
            if not math.isfinite(msg.thrust):
                self.reject("setpoints_rejected_nonfinite", "non-finite thrust")
                return None
            thrust = self.clamp(float(msg.thrust), 0.0, 1.0)
        if att:
            q = self.checked_quaternion(msg, 0.1)  # PX4: within 0.1 of unit length, then normalised
            if q is None:
                return None
            n = math.sqrt(sum(c * c for c in q))
            if abs(n - 1.0) > 1e-3:
                self.counters["setpoints_clamped"] += 1
            q = tuple(c / n for c in q)
            return Setpoint("attitude", self.t, tm, q=q, thrust=thrust)
        r = [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate]
        if not _finite(r[0], r[1]):
            self.reject("setpoints_rejected_nonfinite", "non-finite body rate")
            return None
        if tm & 4 or not math.isfinite(r[2]):
            r[2] = 0.0
        lim = self.att.gains.rate_max_rad_s
        rates_frd = np.array([self.clamp(float(r[i]), -lim[i], lim[i]) for i in range(3)])
        return Setpoint("rates", self.t, tm, rates_frd=rates_frd, thrust=thrust)

    def _on_SET_ACTUATOR_CONTROL_TARGET(self, msg) -> None:
        """PX4 <= 1.13: group 0 = roll, pitch, yaw (-1..1), throttle (0..1); applied directly in OFFBOARD."""
        if not self.for_us(msg.target_system, msg.target_component):
            self.counters["setpoints_other_target"] += 1
            return
        if msg.group_mlx != 0:
            self.reject("setpoints_rejected_invalid", f"actuator group {msg.group_mlx} (only 0 is supported)")
            return
        c = [float(v) for v in msg.controls[:4]]
        if not _finite(*c):
            self.reject("setpoints_rejected_nonfinite", "non-finite actuator control")
            return
        torque = np.array([self.clamp(c[i], -1.0, 1.0) for i in range(3)])
        thrust = self.clamp(c[3], 0.0, 1.0)
        self.accept_setpoint(Setpoint("actuator", self.t, 0, thrust=thrust, torque_norm_frd=torque))


# ================================================================================================= ArduCopter


class ArduPilotAutopilot(Autopilot):
    """ArduCopter on the wire. Boots in STABILIZE, disarmed, nothing streamed but HEARTBEAT."""

    personality = "ardupilot"
    autopilot_type = M.MAV_AUTOPILOT_ARDUPILOTMEGA
    refuse = M.MAV_RESULT_FAILED
    SUPPORTED = {0: B_LEVEL_ZERO_THRUST, 4: B_HOLD, 5: B_HOLD, 6: B_RTL, 9: B_LAND, 17: B_HOLD, 20: B_OFFBOARD}
    ARMABLE = (0, 4, 5, 20)  # mode.h allows_arming(): STABILIZE, GUIDED, LOITER, GUIDED_NOGPS (not LAND/RTL/BRAKE)
    GUIDED_MODES = (4, 20)

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.custom_mode = COPTER_MODES["STABILIZE"]
        self.behaviour = B_LEVEL_ZERO_THRUST
        self.guided_timed_out = False
        # stream groups of REQUEST_DATA_STREAM (GCS_MAVLink_Parameters.cpp), restricted to what simbridge makes
        self.groups = {
            M.MAV_DATA_STREAM_EXTENDED_STATUS: ["SYS_STATUS"],
            M.MAV_DATA_STREAM_POSITION: ["LOCAL_POSITION_NED"],
            M.MAV_DATA_STREAM_EXTRA1: ["ATTITUDE"],
            M.MAV_DATA_STREAM_EXTRA3: ["SYSTEM_TIME"],
        }

    def mode_name(self) -> str:
        return COPTER_MODE_NAMES.get(self.custom_mode, str(self.custom_mode))

    def land_speed(self) -> float:
        return self.param("LAND_SPEED") / 100.0

    def base_mode(self) -> int:
        bm = M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.custom_mode in (4, 5, 6, 17) and self.behaviour != B_OFFBOARD:
            bm |= M.MAV_MODE_FLAG_GUIDED_ENABLED  # the NE position controller is running
        if self.armed:
            bm |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return bm

    def system_status(self) -> int:
        if self.failsafe:
            return M.MAV_STATE_CRITICAL
        return M.MAV_STATE_STANDBY if self.vehicle.on_ground() else M.MAV_STATE_ACTIVE

    def can_arm(self) -> tuple[bool, str]:
        if self.custom_mode not in self.ARMABLE:
            return False, f"Mode not armable ({self.mode_name()})"
        return True, ""

    def force_skips_arm_checks(self, code: int) -> bool:
        return code in (AP_MAGIC_FORCE_ARM, MAGIC_FORCE)

    def disarm_in_air_allowed(self) -> bool:
        return self.custom_mode == COPTER_MODES["STABILIZE"]  # manual-throttle modes may disarm in flight

    def auto_disarm_after_s(self):
        d = self.param("DISARM_DELAY")
        return d if d > 0 else None

    def signal_present(self) -> bool:
        return self.last_setpoint_s is not None and self.t - self.last_setpoint_s < self.param("GUID_TIMEOUT")

    def accept_setpoint_now(self) -> bool:
        return self.custom_mode in self.GUIDED_MODES  # handled only in guided modes

    def set_copter_mode(self, number: int, reason: str = "") -> bool:
        if number not in self.SUPPORTED:
            return False
        if number == self.custom_mode:
            return True
        prev = self.mode_name()
        self.custom_mode = number
        self.failsafe = False
        self.guided_timed_out = False
        self.setpoint = None
        self.enter_behaviour(self.SUPPORTED[number])
        if number == COPTER_MODES["GUIDED"]:
            self.behaviour = B_HOLD  # guided starts holding position; SET_ATTITUDE_TARGET switches to angle control
        if number in self.GUIDED_MODES:
            self.vehicle.start_scenario()
        self.log(f"mode {prev} -> {self.mode_name()}{' (' + reason + ')' if reason else ''}")
        self.send(self.heartbeat())
        return True

    def handle_set_mode_command(self, msg, base: int, p2: float, p3: float) -> int:
        """GCS_Common.cpp _set_mode_common: needs the CUSTOM bit (else DENIED); a refused change is FAILED."""
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return M.MAV_RESULT_DENIED
        if not self.set_copter_mode(int(p2), "GCS command"):
            self.statustext(f"Mode change to {COPTER_MODE_NAMES.get(int(p2), int(p2))} failed",
                            M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_FAILED
        return M.MAV_RESULT_ACCEPTED

    def handle_set_mode_message(self, msg) -> None:
        result = self.handle_set_mode_command(msg, msg.base_mode, float(msg.custom_mode), 0.0)
        self.ack(msg, M.MAVLINK_MSG_ID_SET_MODE, result)  # ArduPilot acks SET_MODE with command = 11

    def personality_command(self, msg, cmd: int, p: tuple) -> int:
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            if self.custom_mode != COPTER_MODES["GUIDED"] or not self.armed or not math.isfinite(p[6]):
                return M.MAV_RESULT_FAILED
            self.enter_behaviour(B_HOLD)
            self.hold_target[2] = frames.ned_to_enu(self.home_ned)[2] + max(0.0, float(p[6]))
            self.behaviour = B_TAKEOFF
            return M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_NAV_LAND:
            return M.MAV_RESULT_ACCEPTED if self.set_copter_mode(COPTER_MODES["LAND"], "command") \
                else M.MAV_RESULT_FAILED
        return M.MAV_RESULT_UNSUPPORTED

    def _on_REQUEST_DATA_STREAM(self, msg) -> None:
        if not self.for_us(msg.target_system, msg.target_component):
            return
        groups = list(self.groups) if msg.req_stream_id == M.MAV_DATA_STREAM_ALL else [msg.req_stream_id]
        hz = float(msg.req_message_rate) if msg.start_stop else 0.0
        for g in groups:
            for name in self.groups.get(g, []):
                self.interval_steps[STREAM_IDS[name]] = self._hz_to_steps(hz)

    def parse_attitude_target(self, msg) -> Setpoint | None:
        """GCS_MAVLink_Copter.cpp handle_message_set_attitude_target."""
        tm = msg.type_mask
        if tm & T_THR_IGNORE:
            self.reject("setpoints_rejected_invalid", "THROTTLE_IGNORE set")
            return None
        rate_bits = tm & 7
        if rate_bits not in (0, 7):
            self.reject("setpoints_rejected_invalid", f"type_mask {tm}: some but not all rates ignored")
            return None
        att = not tm & T_ATT_IGNORE
        rates = rate_bits == 0
        if not att and not rates:
            self.reject("setpoints_rejected_invalid", f"type_mask {tm}: neither attitude nor rates")
            return None
        if not math.isfinite(msg.thrust):
            self.reject("setpoints_rejected_nonfinite", "non-finite thrust")
            return None
        lo = -1.0 if int(self.param("GUID_OPTIONS")) & GUID_OPTIONS_THRUST else 0.0
        thrust = self.clamp(float(msg.thrust), lo, 1.0)
        if att:
            q = self.checked_quaternion(msg, 1e-3)  # ArduCopter: unit length within 1e-3 or rejected
            if q is None:
                return None
            return Setpoint("attitude", self.t, tm, q=q, thrust=thrust)
        r = [msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate]
        if not _finite(*r):
            self.reject("setpoints_rejected_nonfinite", "non-finite body rate")
            return None
        lim = self.att.gains.rate_max_rad_s
        rates_frd = np.array([self.clamp(float(r[i]), -lim[i], lim[i]) for i in range(3)])
        return Setpoint("rates", self.t, tm, rates_frd=rates_frd, thrust=thrust)

    def accept_setpoint(self, sp: Setpoint) -> None:
        super().accept_setpoint(sp)
        self.guided_timed_out = False
        if self.behaviour != B_OFFBOARD:
            self.enter_behaviour(B_OFFBOARD)  # GUIDED switches to angle/rate control; no mode change

    def check_liveness(self) -> None:
        """GUID_TIMEOUT: angle/rate control without setpoints -> level at current yaw, zero rates, climb 0."""
        if (self.behaviour == B_OFFBOARD and self.setpoint is not None and not self.guided_timed_out
                and not self.signal_present()):
            self.guided_timed_out = True
            self.counters["guided_timeouts"] += 1
            self.setpoint = Setpoint("level", self.t)
            self.log(f"guided timeout ({self.param('GUID_TIMEOUT'):g} s): levelling, climb rate 0, no mode change")

    def thrust_is_thrust(self) -> bool:
        return bool(int(self.param("GUID_OPTIONS")) & GUID_OPTIONS_THRUST)

    def climb_rate_thrust(self, vz_sp: float, on_ground: bool) -> float:
        """ArduCopter's climb-rate meaning of thrust: a vertical speed loop (the position controller's z axis)."""
        x = self.vehicle.x
        if on_ground and vz_sp <= 0.0:
            self.pos.reset()
            return 0.0
        thrust, _ = self.pos.update(x, None, float(x[8]), self.vehicle.dt_s, vz_sp=vz_sp, hold_xy=False)
        c = max(math.cos(x[6]) * math.cos(x[7]), 0.5)
        return min(thrust / c, self.model.thrust_max_N)

    def thrust_newtons(self, sp: Setpoint) -> float:
        if self.thrust_is_thrust():
            return max(0.0, sp.thrust) * self.model.thrust_max_N
        up, dn = self.param("WPNAV_SPEED_UP") / 100.0, self.param("WPNAV_SPEED_DN") / 100.0
        t = sp.thrust
        vz = (t - 0.5) * 2.0 * (up if t > 0.5 else dn)
        return self.climb_rate_thrust(vz, self.vehicle.on_ground())

    def offboard_actuation(self, on_ground: bool):
        sp = self.setpoint
        if sp is None or sp.kind == "level":
            # GUIDED_NOGPS entry or after the guided timeout: level at the current yaw, zero climb rate
            thrust = self.climb_rate_thrust(0.0, on_ground)
            return self.attitude_control(level_quaternion_ned(self.vehicle.yaw_ned()), thrust, on_ground)
        return super().offboard_actuation(on_ground)

    def progress_behaviour(self, on_ground: bool) -> None:
        if self.behaviour == B_TAKEOFF and self.hold_target is not None:
            if abs(self.vehicle.x[2] - self.hold_target[2]) < 0.1:
                self.behaviour = B_HOLD
        elif self.behaviour == B_RTL and self.armed and self.hold_target is not None:
            home_up = frames.ned_to_enu(self.home_ned)
            if math.hypot(self.vehicle.x[0] - home_up[0], self.vehicle.x[1] - home_up[1]) < 0.5:
                self.behaviour = B_LAND

    def sw_version(self) -> int:
        return (4 << 24) | (5 << 16) | (7 << 8) | 255  # OURS: reports ArduCopter 4.5.7 (a 2024 stable release)

    def capabilities(self) -> int:
        return super().capabilities() | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST


def make_autopilot(vehicle: SimVehicle, options: BridgeOptions, encoder=None, log=None) -> Autopilot:
    cls = {"px4": PX4Autopilot, "ardupilot": ArduPilotAutopilot}.get(options.personality)
    if cls is None:
        raise ValueError(f"unknown personality {options.personality!r}; expected px4 or ardupilot")
    return cls(vehicle, options, encoder, log)
