"""A lockstep exchange's plant steps in one compiled call, where the autopilot's per-step round would do nothing but
hand the same actuator setpoint to the plant (issue 19).

:meth:`SimBridge.step` runs, per plant step, the autopilot's ``tick`` (liveness, took-off, auto-disarm, mode
progress), its ``actuation``, the vehicle's step (plant + the estimate model's delay line), the truth log, the hold
window and the sim-time streams. Under a SET_ACTUATOR_CONTROL_TARGET setpoint in OFFBOARD, armed, airborne and
already taken off, with the setpoint stream alive, no hold window open and no stream or truth row falling due, all
of that is the same thrust and torques handed to the plant each step: :func:`offboard.model.plant_fold.held_steps`
takes those steps in one call. :meth:`LockstepFold.run` says how many steps it may take, and takes them; the
caller flies the rest of the period (and any step at which the round has work) its general way, so a flight flies
the same bits either way (``tests/test_simbridge_fold.py``).
"""

from __future__ import annotations

import math

from offboard.model.plant_fold import HeldSteps, held_steps

from .autopilot.behaviours import OFFBOARD, BehavioursMixin
from .autopilot.core import Autopilot
from .autopilot.setpoints import KIND_ACTUATOR
from .vehicle import LANDED_MAX_CLIMB_M_S, LANDED_ON_GROUND_Z_M

__all__ = ["LockstepFold"]


def _round_is_the_base(ap) -> bool:
    """The personality takes actuator setpoints and keeps the base per-step round (``tick``, ``actuation``,
    ``offboard_actuation``, ``actuator_control``), whose idle case :meth:`LockstepFold.run` knows; its own hooks
    (``check_liveness``, ``progress_behaviour``) are idle in OFFBOARD with the setpoint stream alive (PX4's and
    ArduPilot's both)."""
    cls = type(ap)
    return bool(getattr(cls, "ACCEPTS_ACTUATOR_CONTROL", False)) and (
        cls.tick is Autopilot.tick and cls.actuation is BehavioursMixin.actuation
        and cls.offboard_actuation is BehavioursMixin.offboard_actuation
        and cls.actuator_control is BehavioursMixin.actuator_control)


class LockstepFold:
    """Folds the plant steps of a lockstep period for one :class:`~simbridge.bridge.SimBridge` (its vehicle and
    autopilot), whenever :meth:`run` finds the per-step round idle."""

    def __init__(self, bridge, exclude: tuple, truth_every_steps: int):
        self.bridge = bridge
        self.exclude = exclude
        self.truth_every = truth_every_steps
        v = bridge.vehicle
        self.held = HeldSteps(v.plant, v.noise)
        self.enabled = v.plant.fused and _round_is_the_base(bridge.autopilot)

    def _limit(self, n: int) -> int:
        """How many of the next ``n`` steps the round leaves idle as far as its schedule goes: none ends on a step at
        which a stream (the schedule's next) or a truth row falls due."""
        b = self.bridge
        ap, steps = b.autopilot, b.vehicle.steps
        due = ap._due
        if due is None or due.exclude is not self.exclude or due.version != ap.streams_version or due.last > steps:
            return 0
        n = min(n, due.next - 1 - steps)  # steps ending before due.next: nothing due (due_streams answers ())
        if b.truth is not None:
            k = self.truth_every
            n = min(n, (steps // k + 1) * k - 1 - steps)
        return n

    def run(self, n: int) -> int:
        """Take up to ``n`` plant steps in one call if the round is idle over them; returns how many were taken (0:
        fly the next one the general way)."""
        if not self.enabled:
            return 0
        b = self.bridge
        ap = b.autopilot
        sp = ap.setpoint
        if (not ap.armed or ap.behaviour is not OFFBOARD or b._behaviour is not OFFBOARD or sp is None
                or sp.kind is not KIND_ACTUATOR or not ap.took_off):
            return 0
        w = b.hold_watch
        if w is not None and w.active:
            return 0
        n = self._limit(n)
        if n <= 0:
            return 0
        # check_liveness is idle while the stream is alive at every step's tick: at the last one (t only grows)
        plant = b.vehicle.plant
        last = ap.last_setpoint_s
        if last is None or not (plant.steps + n - 1) * plant.dt_s - last < ap.params[ap.SETPOINT_TIMEOUT_PARAM][0]:
            return 0
        # the actuation of every step of the period (the same setpoint): once, with its side effects (the last_*
        # that ATTITUDE_TARGET / ACTUATOR_CONTROL_TARGET report; the same values at every step)
        thrust_N, torque = ap.actuator_control(sp, ap.thrust_newtons(sp))
        isf = math.isfinite
        if not (isf(thrust_N) and isf(torque[0]) and isf(torque[1]) and isf(torque[2])):
            return 0  # the general step replaces it (and says so)
        done = held_steps(self.held, thrust_N, torque, n, LANDED_ON_GROUND_Z_M, LANDED_MAX_CLIMB_M_S)
        if done:
            ap.ground_since_s = None  # tick's airborne branch, at every step taken
        return done
