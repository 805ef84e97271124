"""The autopilot shell: what PX4 (or ArduCopter) does on the wire around the plant.

An :class:`Autopilot` takes decoded pymavlink messages (:meth:`Autopilot.handle`), is ticked once per plant step
(:meth:`Autopilot.tick`, then :meth:`Autopilot.actuation` gives thrust and torques for the step), and queues the
messages it wants sent in :attr:`Autopilot.outbox` (pymavlink message objects; the link sends them). It does no
I/O itself, so the offboard service's tests can drive it in-process.

Two personalities share the machinery (``core.py`` and its parts: ``commands``, ``setpoints``, ``behaviours``,
``messages``):

* :class:`PX4Autopilot` (``px4.py``) - MAV_AUTOPILOT_PX4, packed custom_mode, OFFBOARD only with a live setpoint
  stream, COM_OF_LOSS_T -> AUTO/LOITER failsafe, refusals TEMPORARILY_REJECTED.
* :class:`ArduPilotAutopilot` (``ardupilot.py``) - MAV_AUTOPILOT_ARDUPILOTMEGA, copter mode numbers, GUIDED_NOGPS
  and GUIDED take SET_ATTITUDE_TARGET, thrust per GUID_OPTIONS, GUID_TIMEOUT levels the vehicle, refusals FAILED,
  no streams until requested.

Facts and sources: ``../shared/reference/mavlink-autopilots.md``. Frames: :mod:`offboard.model.frames`,
``docs/frames.md``. The wire vocabulary (modes, masks, codes) is :mod:`offboard.mavlink.protocol`.
"""

from __future__ import annotations

from ..options import BridgeOptions
from ..vehicle import SimVehicle
from .ardupilot import ArduPilotAutopilot
from .behaviours import Behaviour
from .core import Autopilot
from .px4 import PX4Autopilot
from .setpoints import Setpoint, SetpointKind

__all__ = ["Autopilot", "PX4Autopilot", "ArduPilotAutopilot", "make_autopilot", "Setpoint", "SetpointKind",
           "Behaviour", "PERSONALITY_CLASSES"]

PERSONALITY_CLASSES = {"px4": PX4Autopilot, "ardupilot": ArduPilotAutopilot}


def make_autopilot(vehicle: SimVehicle, options: BridgeOptions, encoder=None, log=None,
                   link_counters: dict | None = None) -> Autopilot:
    """The personality ``options.personality`` around ``vehicle``. ``encoder``: the pymavlink MAVLink object whose
    sequence numbers and signing the messages use; ``link_counters``: the transport's counters (SYS_STATUS
    errors_comm reports their ``bad_datagrams``)."""
    cls = PERSONALITY_CLASSES.get(options.personality)
    if cls is None:
        raise ValueError(f"unknown personality {options.personality!r}; expected px4 or ardupilot")
    return cls(vehicle, options, encoder, log, link_counters)
