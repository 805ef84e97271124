"""simbridge: the built-in MAVLink quadrotor (docs/design.md §1, 3, 6).

The paper's plant (:mod:`offboard.model.plant`) and disturbance (:mod:`offboard.model.scenario`) inside an autopilot
shell that behaves on the wire like PX4 (default) or ArduCopter. In-process API:

* :class:`simbridge.vehicle.SimVehicle` - plant + ground + scenario-clock disturbance, state in MAVLink frames;
* :class:`simbridge.autopilot.PX4Autopilot` / :class:`~simbridge.autopilot.ArduPilotAutopilot` (the package
  ``simbridge/autopilot/``) - modes, arming, setpoints, failsafes; consumes pymavlink messages, queues replies in
  ``outbox``; no I/O;
* :class:`simbridge.bridge.SimBridge` - the two together on a UDP socket, real time or lockstep;
* :class:`simbridge.options.BridgeOptions` - every setting (``python -m simbridge --help`` maps onto it).
"""

from .options import BridgeOptions

__all__ = ["BridgeOptions", "SimBridge", "SimVehicle", "make_autopilot"]


def __getattr__(name):  # lazy: importing simbridge stays cheap (no numba compile) until something is used
    if name == "SimBridge":
        from .bridge import SimBridge

        return SimBridge
    if name == "SimVehicle":
        from .vehicle import SimVehicle

        return SimVehicle
    if name == "make_autopilot":
        from .autopilot import make_autopilot

        return make_autopilot
    raise AttributeError(name)
