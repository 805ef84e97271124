"""The start-up allowance of the position-error limits (OURS, issue 21; the paper has no supervisor).

The supervisor's hand-over at ``max_position_error_m`` and the Simplex switch's ``max_error_m`` are judged in full only
from ``arm_after_s`` on (10 s, [outcome] settle_s): before it the error is the start-up's (the paper starts 1.41 m
off its reference; px4-pos's start-up on x500 with disturbance x2 runs 1.65 m off at 4-5 s and is back to 0.4 m by
8 s). Not judged at all, a run could drift from the path in the last seconds of the start-up and cross the 2 m loss
at the instant the check armed, handed over at its own ``lost_at_s`` (measured: SIH, ArduCopter loop, rates, square,
rate gains x0.3: 0.46 m at 5 s, 0.52 m at 9 s, 2.33 m at 9.9 s, 2.70 m at 10.0 s: handed over and lost at 10.0 s).

So the first half of the start-up stays unjudged, and over the second half the limit comes down to its value at
``arm_after_s``: from t_mid, halfway from the flight's first step t_first to ``arm_after_s``, the limit is raised by

    allowance(t) = e_mid (arm_after_s - t) / (arm_after_s - t_mid)      t_mid <= t < arm_after_s

where e_mid is the error at the first step at or after t_mid. It is continuous at ``arm_after_s`` (no step down to the
limit at the instant the loss is judged), never fires at t_mid (the error there is e_mid, under e_mid + the limit),
and catches a run whose error grows by the limit above a straight line to 0 at ``arm_after_s``: the SIH run above
is handed over at 9.7 s at 1.51 m. OURS: the midpoint is where (18) has shrunk the paper's position envelope to
rho = 0.1 + 3.9 exp(-1) = 1.53 m (1.5 m: the hand-over limit); measured (docs/results/stress-simplex.md section 7):

* a straight line from the first step's error down to 0 over the whole start-up (tried first) handed over px4-pos
  flying the paper start-up for SSNN-APPC (``tests/test_simplex.py``: 2.6 m at 3 s, back to 0.9 m by 6 s) at 2.46 s;
* that error held over the first half, then down (tried second), handed over start-ups that converge: px4-pos on
  x500 with disturbance x2 at 3.0 s at 1.5 m (unjudged it flies to the jump, handed over at 32.4 s), with the gusts
  at 3.3 s (11.7 s), noiseless and noisy, and 12 more of the stress matrix's 200 supervised cells 0.4-8.9 s earlier;
* this rule changes none of those 200 cells.
"""

from __future__ import annotations

import math

import numpy as np

from ..jit import jitable

__all__ = ["startup_allowance_m", "startup_limit_m", "new_startup_state"]


def new_startup_state():
    """The state :func:`startup_allowance_m` keeps (NaN: not yet seen): t_first, t_mid's step time, e_mid (s, s, m)."""
    return np.full(3, math.nan)


@jitable
def startup_allowance_m(t_s: float, err_m: float, arm_after_s: float, state) -> float:
    """The metres added to a position-error limit at ``t_s`` with the error ``err_m`` (module docstring): inf in the
    unjudged first half of the start-up (skip the test), the allowance over the second half, 0 from ``arm_after_s``
    on. ``state`` (:func:`new_startup_state`, refilled with NaN at a restart) is advanced in place."""
    if not t_s < arm_after_s:
        return 0.0
    if math.isnan(state[0]):
        state[0] = t_s
    if t_s < 0.5 * (state[0] + arm_after_s):
        return math.inf
    if math.isnan(state[1]):
        state[1] = t_s
        state[2] = err_m if math.isfinite(err_m) else 0.0
    span = arm_after_s - state[1]
    if not span > 0.0:
        return 0.0
    return state[2] * max(0.0, min(1.0, (arm_after_s - t_s) / span))


@jitable
def startup_limit_m(t_s: float, err_m: float, limit_m: float, cap_m: float, arm_after_s: float, state) -> float:
    """A position-error limit at ``t_s``: ``limit_m`` plus :func:`startup_allowance_m`, and before ``arm_after_s``
    never above ``cap_m`` (the start-up's cap: [supervisor] startup_max_position_error_m, [simplex]
    startup_max_error_m), so the unjudged first half is judged against ``cap_m``. ``state`` as for the allowance."""
    limit = limit_m + startup_allowance_m(t_s, err_m, arm_after_s, state)
    return min(limit, cap_m) if t_s < arm_after_s else limit
