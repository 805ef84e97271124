"""The stock PX4 / ArduCopter attitude and rate loops: the one implementation is :mod:`offboard.model.stock_loops`
(a shared layer, so the offline loop flies the same code); re-exported here under simbridge's historical name."""

from offboard.model.stock_loops import *  # noqa: F401,F403
from offboard.model.stock_loops import __all__  # noqa: F401
