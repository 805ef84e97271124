"""The setpoint encoder: the one implementation is :mod:`offboard.setpoints` (pure, below both loops, so the offline
loop sends the vehicle what the service sends); re-exported here, where the service and its tests name it."""

from ..setpoints import *  # noqa: F401,F403
from ..setpoints import __all__  # noqa: F401
