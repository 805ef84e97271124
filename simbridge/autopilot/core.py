"""The autopilot core: message dispatch, addressing, ACK / STATUSTEXT, counters and the per-step tick.

:class:`Autopilot` is assembled from one mixin per job, each in its own module and each owning its own state
(set up by its ``_init_*``):

* :class:`~.commands.CommandsMixin` - COMMAND_LONG / _INT, arming, SET_MODE, stream requests, parameters;
* :class:`~.setpoints.SetpointsMixin` - SET_ATTITUDE_TARGET / SET_ACTUATOR_CONTROL_TARGET validation;
* :class:`~.behaviours.BehavioursMixin` - what each mode does, and the thrust and torques of each step;
* :class:`~.messages.MessagesMixin` - the message builders and the stream schedule.

They are mixins rather than separate objects because they all act on one vehicle state (armed, mode, behaviour,
setpoint, home) and a personality overrides hooks in several of them; as separate objects each would hold a
reference back to the autopilot and reach through it, which is the same coupling with more indirection.
Incoming messages go to ``_on_<MESSAGE NAME>`` wherever it is defined; outgoing ones come from ``_msg_<NAME>``.
The personalities (``px4.py``, ``ardupilot.py``) are tables plus the hooks each mixin documents.
"""

from __future__ import annotations

import sys
import time

from offboard.mavlink.protocol import M

from ..options import BridgeOptions
from ..vehicle import SimVehicle
from .behaviours import BehavioursMixin
from .commands import CommandsMixin
from .messages import MessagesMixin
from .setpoints import SetpointsMixin

__all__ = ["Autopilot", "TOOK_OFF_HEIGHT_M", "COUNTERS", "handler_attribute"]

# OURS: an armed vehicle higher than this (m) and off the ground has taken off (auto-disarm then uses the
# landed timeout, not the preflight one)
TOOK_OFF_HEIGHT_M = 0.05
# messages that need no handler and are not counted as unsupported
IGNORED_MESSAGES = frozenset({"HEARTBEAT", "BAD_DATA", "RADIO_STATUS", "SYSTEM_TIME", "PING"})
# message name -> its handler's attribute name "_on_<NAME>", interned: getattr with a freshly built string misses the
# type's attribute cache and walks the mixins every time (a setpoint every step). Bounded: the names are
# the dialect's message types.
_HANDLER_ATTRIBUTES: dict[str, str] = {}


def handler_attribute(name: str) -> str:
    """``"_on_" + name``, interned once per message name."""
    attribute = _HANDLER_ATTRIBUTES.get(name)
    if attribute is None:
        attribute = _HANDLER_ATTRIBUTES[name] = sys.intern("_on_" + name)
    return attribute


# the autopilot's counters (``--stats`` keys, with the link's and the fault injector's)
COUNTERS = ("messages", "commands", "commands_other_target", "setpoints_accepted", "setpoints_clamped",
            "setpoints_rejected_nonfinite", "setpoints_rejected_invalid", "setpoints_other_target",
            "setpoints_ignored_mode", "unsupported_messages", "failsafe_offboard_loss", "guided_timeouts",
            "params_rejected", "commands_denied_range", "stream_requests_denied")


class Autopilot(CommandsMixin, SetpointsMixin, BehavioursMixin, MessagesMixin):
    """Shared machinery. Subclasses supply the personality: the class attributes below, the tables and hooks each
    mixin documents."""

    personality = "base"  # key of options.DEFAULT_PARAMS / DEFAULT_RATES_HZ
    autopilot_type = M.MAV_AUTOPILOT_GENERIC
    BOOT_MODE: int  # custom_mode at boot
    MODE_BEHAVIOUR: dict  # custom_mode -> Behaviour

    def __init__(self, vehicle: SimVehicle, options: BridgeOptions, encoder=None, log=None,
                 link_counters: dict | None = None):
        self.vehicle = vehicle
        self.options = options
        self.mav = encoder if encoder is not None else M.MAVLink(None, options.sysid, options.compid)
        self.sysid, self.compid = options.sysid, options.compid
        self._log = log or (lambda text: print(f"simbridge: {text}", file=sys.stderr, flush=True))
        self._last_warn: dict[str, float] = {}
        self.outbox: list = []  # pymavlink messages to send; the link drains it
        self.model = vehicle.params
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.link_counters = link_counters if link_counters is not None else {}  # the transport's (bad_datagrams)
        self._init_params()
        self._init_streams()
        self._init_setpoints()
        self.armed = False
        self.took_off = False
        self.ground_since_s: float | None = None
        self.failsafe = False
        self.custom_mode = int(self.BOOT_MODE)
        self.home_ned = vehicle.position_ned()
        self._init_behaviours(self.MODE_BEHAVIOUR[self.BOOT_MODE])

    @property
    def t(self) -> float:
        """Sim time (s): the plant's ``t_s`` (steps * dt_s), read here rather than through the vehicle's property
        (the per-step checks read it; the same float)."""
        plant = self.vehicle.plant
        return plant.steps * plant.dt_s

    # ------------------------------------------------------------------------------------------------ speaking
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
        self.send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))  # char[50]

    def ack(self, msg, command: int, result: int) -> None:
        self.send(self.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def for_us(self, target_system: int, target_component: int | None) -> bool:
        if target_system not in (0, self.sysid):
            return False
        return target_component is None or target_component in (0, self.compid)

    # --------------------------------------------------------------------------------------------- messages in
    def handle(self, msg) -> bool:
        """Process one decoded message. Returns True if it was a valid setpoint, or a well-formed one its mode ignores
        (lockstep advances on these)."""
        self._setpoint_ticked = False
        self.counters["messages"] += 1
        name = msg.get_type()
        fn = getattr(self, _HANDLER_ATTRIBUTES.get(name) or handler_attribute(name), None)
        if fn is None:
            if name not in IGNORED_MESSAGES:
                self.counters["unsupported_messages"] += 1
            return False
        fn(msg)
        return self._setpoint_ticked

    def _on_TIMESYNC(self, msg) -> None:
        if msg.tc1 == 0:  # a request: answer with our clock (sim time, ns) and the request's ts1, as PX4
            # (mavlink_timesync.cpp) and ArduPilot (handle_timesync) do; at least 1 ns, since tc1 = 0 would make
            # the answer a request (a lockstep sim's clock is 0 until the first setpoint)
            self.send(self.mav.timesync_encode(max(1, self.vehicle.time_boot_us * 1000), msg.ts1))

    # ------------------------------------------------------------------------------------------------- per step
    def tick(self) -> bool:
        """Once per plant step, before :meth:`actuation`: liveness, failsafes, auto-disarm, mode progress. Returns
        whether the vehicle is on the ground (what :meth:`actuation` of the same step may be given: nothing here
        moves the plant)."""
        self.check_liveness()
        v = self.vehicle
        on_ground = v.on_ground()
        if self.armed:
            if not self.took_off and not on_ground and v.x[2] > TOOK_OFF_HEIGHT_M:  # (once is enough)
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
        return on_ground

    def check_liveness(self) -> None:
        """Personality hook: setpoint-stream failsafes."""

    def progress_behaviour(self, on_ground: bool) -> None:
        """Personality hook: a behaviour that finishes by itself (takeoff reached, RTL over home)."""

