"""The autopilot's stiff attitude/rate loop and position hold: the one implementation is
:mod:`offboard.model.inner_loops` (a shared layer, so the offline loop flies the same code); re-exported here under
simbridge's historical name."""

from offboard.model.inner_loops import *  # noqa: F401,F403
from offboard.model.inner_loops import __all__  # noqa: F401
