"""The Simplex switch (issue 21; OURS, the paper has none): SSNN-APPC flies, a simple safety controller takes over
while recovery is still easy, and gives the vehicle back once the state has sat in the recovery region.

The pattern is Sha's Simplex architecture (L. Sha, "Using simplicity to control complexity", IEEE Software 18(4),
2001; in flight control e.g. Seto, Krogh, Sha, Chutinan, "The Simplex architecture for safe online control system
upgrades", ACC 1998): a high-performance controller, a simple well-understood safety controller, and a decision
module between them that switches to the safety controller while the state is still inside the region the safety
controller is known to recover from. Here:

* **high-performance controller**: SSNN-APPC or its ablations (rbf, none);
* **safety controller**: ``px4-pos`` (``px4_pos.py``: PX4's stock cascade, flown on every airframe the project
  knows; or ``ft-do`` with ``[simplex] safety_controller``, whose take-over is a plain reset), started **bumpless** (:meth:`~offboard.control.px4_pos.PX4PositionController.take_over`: its velocity
  integral set so that its first acceleration setpoint is the one the APPC's last thrust gave along the measured
  attitude, its derivative from the measured velocity); optionally (``safety_observer_bandwidth_rad_s`` > 0, off by
  default) with the disturbance observer of ``accel_observer.py`` run on every step and its estimate taken from the
  reference acceleration px4-pos is given (OURS; configs/paper.toml says what it gains and costs);
* **decision module**: :func:`recoverability` (pure arithmetic on one step) and :class:`SimplexController` (the
  hysteresis and the dwell). Every threshold is ``[simplex]`` (configs/paper.toml says why each value).

The recoverability test (any one reason switches), on the APPC's step:

* ``margin``: the transform's margin 1 - |e_i| / rho_i of (24) below ``min_margin`` on any axis (at 0 the transform
  is singular: that is where the APPC is lost);
* ``saturation``: the saturation duty (the fraction of recent steps with any channel saturated, low-passed over
  ``duty_window_s``) above ``max_saturation_duty``;
* ``tilt`` / ``tilt rate``: acos(cos phi cos theta) above ``max_tilt_rad``, |d phi/dt| or |d theta/dt| above
  ``max_tilt_rate_rad_s``;
* ``predicted tilt`` / ``predicted error``: the plant model (:mod:`offboard.model.predict`, the controller's own
  [model]) run ``horizon_s`` ahead with the step's thrust held and no torque (the vehicle coasting at its measured
  rates), its tilt and its position error against the reference extrapolated at its velocity and acceleration;
* ``error`` / ``error growth``: the position error above ``max_error_m``, or (from ``arm_after_s`` on: the start-up
  transient is the envelope's) growing faster than ``max_error_growth_m_s`` (low-passed as the duty) while above
  ``growth_floor_m``. Before ``arm_after_s`` the error tests (``predicted error`` too) follow the supervisor's
  start-up rule (:mod:`offboard.control.startup_allowance`): over the first half only against
  ``startup_max_error_m``, then with an allowance that comes down to 0 at ``arm_after_s`` (never above
  ``startup_max_error_m``), so that a run leaving the path in the start-up switches to the safety controller before
  the supervisor hands it over.

Which reasons switch (``[simplex] triggers``, OURS, 2026-12-25; docs/results/stress-simplex.md section 9):
``"flight"`` (the default) keeps only :data:`FLIGHT_REASONS`, the true flight leaving the path (``error``,
``error growth``, ``predicted error``); ``"all"`` keeps every reason above. The other five read the APPC's own state,
and they were chosen against the paper's envelope law, under which a margin, a saturation or a tilt past them was
the loss on its way. With the containment of ``envelope.py`` (paper.toml's law) the APPC passes through each of them
and recovers. Measured over the four stress matrices, every switch on one of them handed the vehicle to a px4-pos
that could not hold it (a hand-over, in cells the APPC flies alone), and no switch on one of them saved a cell.
The margin cannot fire at all there: the containment keeps 1 - |e|/rho at 1 - contain_ratio = 0.2 or above.

Persistence: ``tilt`` and ``predicted tilt`` switch only once they have held for ``tilt_trigger_s`` without a break
(:data:`PERSISTENT`), as PX4's failure detector flags a roll or pitch past FD_FAIL_R / FD_FAIL_P only after
FD_FAIL_R_TTRI / FD_FAIL_P_TTRI (0.3 s by default). Below ``horizon_s``, so a predicted tilt still switches before
the tilt is predicted to be reached; one step's prediction (a noisy rate, or the autopilot's attitude loop slewing
to the APPC's first setpoint after a switch back) does not switch.

Hysteresis and dwell: the safety controller flies at least ``min_dwell_s``; the vehicle goes back to the APPC only
after its error, tilt and tilt rate have sat below the ``back_*`` thresholds (each below its switching threshold:
the hysteresis) for ``back_hold_s`` without a break. At the switch back the APPC is re-initialised from the flown
state (:meth:`~offboard.control.cascade.SSNNAPPC.resume`): its attitude command filters start at the vehicle's
attitude and rates, its position filter at its own first input (no derivative kick), its position envelopes re-open
around the measured error, and its attitude envelopes restart
from at least ``back_attitude_rho_rad`` (the safety controller's attitude error is against its own desired attitude,
which is not the APPC's: sized on it, the APPC broke its attitude envelope at once); its networks keep what they
learned. The APPC does not run while the safety controller flies.

Hand-over to the autopilot stays the supervisor's (``offboard.supervisor``): with the Simplex its hard limits are
reached only when the safety controller too has failed to hold the vehicle.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..config import Config
from ..model.plant import PlantParams
from ..model.predict import TORQUE_INPUTS, StatePredictorKernel
from .accel_observer import AccelerationObserver
from .startup_allowance import new_startup_state, startup_limit_m
from .types import AXES, ControlOutput, Controller, Internals, Reference, VehicleState

__all__ = ["SimplexController", "recoverability", "in_recovery_region", "REASONS", "FLIGHT_REASONS", "PERSISTENT",
           "APPC_CONTROLLERS"]

REASONS = ("margin", "saturation", "tilt", "tilt rate", "predicted tilt", "predicted error", "error",
           "error growth")
FLIGHT_REASONS = ("predicted error", "error", "error growth")  # [simplex] triggers = "flight": these alone switch
PERSISTENT = ("tilt", "predicted tilt")  # the reasons that switch only after holding tilt_trigger_s
APPC_CONTROLLERS = ("ssnn-appc", "rbf", "none")
PREDICT_STEP_S = 0.02  # OURS: the prediction's RK4 sub-step (0.3 s in 15 steps: the coasting state is smooth)


def tilt_of(phi: float, theta: float) -> float:
    """The tilt from upright, acos(cos phi cos theta) (rad)."""
    return math.acos(max(-1.0, min(1.0, math.cos(phi) * math.cos(theta))))


def recoverability(x: np.ndarray, p_ref: np.ndarray, envelope: tuple[np.ndarray, np.ndarray], duty: float,
                   growth_m_s: float | None, ahead: tuple[np.ndarray, np.ndarray] | None, c,
                   error_limit_m: float | None = None) -> list[str]:
    """The reasons (module docstring, :data:`REASONS`) the step is no longer easy to recover, empty if none. ``x``:
    the measured 12-state; ``p_ref``: the reference position; ``envelope``: (e, rho), the APPC's six errors and
    envelopes; ``duty``: the low-passed saturation duty; ``growth_m_s``: the low-passed error growth, None before
    ``arm_after_s`` (the growth test waits for it); ``ahead``: (the state ``horizon_s`` ahead, the reference position
    there), None without a prediction; ``c``: [simplex]; ``error_limit_m``: the error tests' limit at this step,
    ``max_error_m`` (the default) from ``arm_after_s`` on, plus the start-up allowance before it, inf in the
    start-up's unjudged first half (:mod:`offboard.control.startup_allowance`). With ``c.triggers`` "flight" only
    :data:`FLIGHT_REASONS` are returned."""
    e, rho = envelope
    predicted, p_ref_ahead = ahead if ahead is not None else (None, None)
    why = []
    margin = 1.0
    for i in range(6):
        if math.isfinite(e[i]) and rho[i] > 0:
            margin = min(margin, 1.0 - abs(e[i]) / rho[i])
    if not margin >= c.min_margin:
        why.append("margin")
    if duty > c.max_saturation_duty:
        why.append("saturation")
    if not tilt_of(x[6], x[7]) <= c.max_tilt_rad:
        why.append("tilt")
    if not max(abs(x[9]), abs(x[10])) <= c.max_tilt_rate_rad_s:
        why.append("tilt rate")
    limit = c.max_error_m if error_limit_m is None else error_limit_m
    judged = limit < math.inf  # the error tests (the start-up's first half is not judged)
    if predicted is not None:
        if not tilt_of(predicted[6], predicted[7]) <= c.max_predicted_tilt_rad:
            why.append("predicted tilt")
        if judged and not float(np.linalg.norm(predicted[0:3] - p_ref_ahead)) <= limit:
            why.append("predicted error")
    if judged:
        err = float(np.linalg.norm(x[0:3] - p_ref))
        if not err <= limit:
            why.append("error")
        elif growth_m_s is not None and err > c.growth_floor_m and growth_m_s > c.max_error_growth_m_s:
            why.append("error growth")
    if c.triggers == "flight":
        return [r for r in why if r in FLIGHT_REASONS]
    return why


def in_recovery_region(x: np.ndarray, p_ref: np.ndarray, c) -> bool:
    """The state the APPC may take back: error, tilt and tilt rate below the ``back_*`` thresholds of [simplex]."""
    return (float(np.linalg.norm(x[0:3] - p_ref)) < c.back_error_m and tilt_of(x[6], x[7]) < c.back_tilt_rad
            and max(abs(x[9]), abs(x[10])) < c.back_tilt_rate_rad_s)


class SimplexController:
    """SSNN-APPC (``primary``) with the px4-pos safety controller (``safety``) and the decision module between them
    (module docstring). The controller contract of ``types.py``; its name is the primary's. :meth:`report` is what
    summary.json says of it (``offboard.runlog``)."""

    def __init__(self, cfg: Config, primary: Controller, safety: Controller, dt_s: float | None = None):
        self.c = cfg.simplex
        self.primary, self.safety = primary, safety
        self.name = primary.name
        self.dt_s = float(dt_s if dt_s is not None else cfg.scenario.dt_s)
        self._core = getattr(primary, "inner", primary)  # a front end's wrapped controller (it has resume)
        self.predictor = StatePredictorKernel(PlantParams.from_model(cfg.model), TORQUE_INPUTS, PREDICT_STEP_S)
        self._x = np.zeros(12)
        self._pred = np.zeros(12)
        self._times = np.zeros(1)
        self._inputs = np.zeros((1, 7))
        self._d = np.zeros(6)
        self._e = np.zeros(6)
        self.switches: list[dict] = []  # over the whole flight: a reset (an offboard re-entry) keeps them
        self.safety_s = 0.0
        self._viol_done = np.zeros(len(AXES), dtype=np.int64)  # violations of the safety's finished phases
        self._nonfinite_done = 0
        # [simplex] safety_observer_bandwidth_rad_s: px4-pos's disturbance observer (OURS; ft-do has its own)
        bw = float(self.c.safety_observer_bandwidth_rad_s) if self.c.safety_controller == "px4-pos" else 0.0
        self.observer = AccelerationObserver(bw, 0.0, cfg.model.mass_kg, cfg.model.gravity_m_s2) if bw > 0 else None
        self._hover_N = float(cfg.model.mass_kg * cfg.model.gravity_m_s2)
        self._sref = Reference()
        # what the controller that flew the last step acted on (the run log's true errors, offboard/sim.py): a front
        # end's filtered state while the APPC flies, the measurement while the safety controller does
        self.seen = VehicleState()
        self.reset()

    # -------------------------------------------------------------------------------------------- contract

    def reset(self) -> None:
        if self.active_is_safety_at_reset():
            self._close_safety_phase(None)
        self.primary.reset()
        self.safety.reset()
        self.active = self.primary
        self._t_prev: float | None = None
        self._since = 0.0  # when the active controller took over
        self._region_since: float | None = None
        self._duty = 0.0
        self._growth = 0.0
        self._err_prev: float | None = None
        self._startup = new_startup_state()  # the start-up allowance's (offboard.control.startup_allowance)
        self._held_since: dict[str, float] = {}  # PERSISTENT reason -> when it began to hold without a break
        self._thrust_prev = self._hover_N
        if self.observer is not None:
            self.observer.reset()

    def active_is_safety_at_reset(self) -> bool:
        return getattr(self, "active", None) is self.safety

    def _close_safety_phase(self, back_at_s: float | None) -> None:
        """The safety controller's phase ends (its counts kept; a reset ends it without a switch back)."""
        ins = self.safety.internals()
        self._viol_done += ins.violations
        self._nonfinite_done += int(ins.nonfinite_events)
        if self.switches:
            self.switches[-1]["back_at_s"] = None if back_at_s is None else round(float(back_at_s), 4)

    @property
    def on_safety(self) -> bool:
        return self.active is self.safety

    @property
    def envelope_flying(self) -> bool:
        """Whether the APPC's envelope flies the vehicle now (the supervisor's recovery re-opens only then)."""
        return not self.on_safety

    def internals(self) -> Internals:
        """The active controller's internals, with the violations and non-finite events of the whole flight."""
        ins = self.active.internals()
        v, n = self._viol_done.copy(), self._nonfinite_done  # the primary's counts persist over its phases
        for ctrl in (self.primary, self.safety) if self.on_safety else (self.primary,):
            other = ctrl.internals() if ctrl is not self.active else ins
            v += other.violations
            n += int(other.nonfinite_events)
        return dataclasses.replace(ins, violations=v, nonfinite_events=n)

    def reopen_envelope(self, axis: int, t_s: float, rho_m: float) -> float:
        """The supervisor's envelope recovery, for the APPC (only while it flies; else nothing happens)."""
        return self.primary.reopen_envelope(axis, t_s, rho_m) if not self.on_safety else rho_m

    def update(self, t_s: float, state: VehicleState, ref: Reference) -> ControlOutput:
        dt = self.dt_s if self._t_prev is None or not 0 < t_s - self._t_prev <= 0.1 else t_s - self._t_prev
        self._t_prev = t_s
        x = self._x
        x[0:3], x[3:6], x[6:9], x[9:12] = state.position_m, state.velocity_m_s, state.euler_rad, state.euler_rate_rad_s
        err = float(np.linalg.norm(x[0:3] - ref.position_m))
        a = min(1.0, dt / self.c.duty_window_s)
        if self._err_prev is not None and math.isfinite(err):
            self._growth += a * ((err - self._err_prev) / dt - self._growth)
        self._err_prev = err if math.isfinite(err) else self._err_prev
        if self.observer is not None:
            self.observer.step(dt, state.velocity_m_s, state.euler_rad, self._thrust_prev)
        out = self._fly(t_s, dt, a, x, state, ref)
        self._thrust_prev = out.thrust_N
        src = getattr(self.primary, "seen", state) if not self.on_safety else state
        seen = self.seen
        seen.position_m[:], seen.velocity_m_s[:] = src.position_m, src.velocity_m_s
        seen.euler_rad[:], seen.euler_rate_rad_s[:] = src.euler_rad, src.euler_rate_rad_s
        return out

    def _fly(self, t_s: float, dt: float, a: float, x: np.ndarray, state: VehicleState, ref: Reference
             ) -> ControlOutput:
        """The step of the controller that flies now, and the decision to switch (``a``: the duty's low-pass gain)."""
        if not self.on_safety:
            out = self.primary.update(t_s, state, ref)
            self._duty += a * (float(bool(out.saturated.any())) - self._duty)
            why = self._test(t_s, x, ref, out)
            if why:
                self._to_safety(t_s, state, ref, out.thrust_N, why)
                out = self._safety_step(t_s, state, ref)
            return out
        out = self._safety_step(t_s, state, ref)
        self.safety_s += dt
        self._duty += a * (float(bool(out.saturated.any())) - self._duty)
        if in_recovery_region(x, ref.position_m, self.c):
            if self._region_since is None:
                self._region_since = t_s
        else:
            self._region_since = None
        if (t_s - self._since >= self.c.min_dwell_s and self._region_since is not None
                and t_s - self._region_since >= self.c.back_hold_s):
            self._to_primary(t_s, state)
            return self.primary.update(t_s, state, ref)
        observe = getattr(self.primary, "observe", None)  # a front end's filter follows the flight (KalmanFrontEnd)
        if observe is not None:
            observe(t_s, state, out.thrust_N)
        return out

    def _safety_ref(self, ref: Reference) -> Reference:
        """The reference the safety controller is given: ``ref`` with the observed disturbance taken from its
        acceleration (PX4's acceleration feed-forward carries it: module docstring); ``ref`` without the observer."""
        if self.observer is None:
            return ref
        r = self._sref
        r.position_m[:], r.velocity_m_s[:] = ref.position_m, ref.velocity_m_s
        r.acceleration_m_s2[:] = ref.acceleration_m_s2 - self.observer.feedforward
        r.yaw_rad, r.yaw_rate_rad_s = ref.yaw_rad, ref.yaw_rate_rad_s
        return r

    def _safety_step(self, t_s: float, state: VehicleState, ref: Reference) -> ControlOutput:
        out = self.safety.update(t_s, state, self._safety_ref(ref))
        primary_out = getattr(self._core, "out", None)
        if primary_out is not None:  # the run log's neuron counts stay the APPC's (px4-pos has none)
            out.internals.neurons[:] = primary_out.internals.neurons
        return out

    # ------------------------------------------------------------------------------------------ decision

    def _test(self, t_s: float, x: np.ndarray, ref: Reference, out: ControlOutput) -> list[str]:
        ins = out.internals
        e = self._e
        e[0:3], e[3:6] = ins.position_error_m, ins.attitude_error_rad
        c = self.c
        pred, ahead = None, None
        if c.horizon_s > 0 and math.isfinite(out.thrust_N):
            self._inputs[0, 0] = out.thrust_N  # thrust held, no torque, the attitude at its measured rate
            self.predictor(x, t_s, t_s + c.horizon_s, self._times, self._inputs, 1, self._d, self._pred)
            h = c.horizon_s
            pred = self._pred
            ahead = ref.position_m + ref.velocity_m_s * h + 0.5 * ref.acceleration_m_s2 * h * h
        limit = startup_limit_m(t_s, float(np.linalg.norm(x[0:3] - ref.position_m)), c.max_error_m,
                                c.startup_max_error_m, c.arm_after_s, self._startup)
        why = recoverability(x, ref.position_m, (e, ins.rho), self._duty,
                             self._growth if t_s >= c.arm_after_s else None, None if pred is None else (pred, ahead),
                             c, limit)
        return self._persisted(t_s, why)

    def _persisted(self, t_s: float, why: list[str]) -> list[str]:
        """``why`` less the PERSISTENT reasons that have not yet held ``tilt_trigger_s`` without a break."""
        held = self._held_since
        for r in PERSISTENT:
            if r not in why:
                held.pop(r, None)
            elif r not in held:
                held[r] = t_s
        due = self.c.tilt_trigger_s - 1e-9  # (a clock of float sums: 0.1 s of 1 ms steps may come to 0.0999...)
        return [r for r in why if r not in held or t_s - held[r] >= due]

    def _to_safety(self, t_s: float, state: VehicleState, ref: Reference, thrust_N: float, why: list[str]) -> None:
        self.safety.take_over(t_s, state, self._safety_ref(ref), thrust_N)
        self.active, self._since, self._region_since = self.safety, t_s, None
        self._held_since.clear()
        self.switches.append({"at_s": round(float(t_s), 4), "back_at_s": None, "reasons": list(why)})

    def _to_primary(self, t_s: float, state: VehicleState) -> None:
        ins = self.safety.internals()
        core = self._core
        core.last_error = np.concatenate([ins.position_error_m, ins.attitude_error_rad])
        self._close_safety_phase(t_s)
        core.resume(t_s, self.c.reopen_fraction, state, self.c.back_attitude_rho_rad)
        self.active, self._since, self._region_since = self.primary, t_s, None
        self._duty = 0.0
        self._held_since.clear()

    def report(self) -> dict:
        """summary.json's Simplex keys (``offboard.runlog``): the safety controller's seconds, every switch (when,
        back when, why) and the reasons that ever fired."""
        reasons = sorted({r for s in self.switches for r in s["reasons"]}, key=REASONS.index)
        return {"safety_s": float(self.safety_s), "switches": [dict(s) for s in self.switches], "reasons": reasons}
