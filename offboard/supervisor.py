"""The supervisor: graceful degradation between the controller and the vehicle (issue 9; OURS, the paper has none).

It sits outside the pure maths (DESIGN 2): after every controller step, before the setpoint goes out, it looks at
the step and may do one of two things.

**Envelope recovery.** SSNN-APPC's transform (24), eps = tan(pi e / (2 rho)), is singular at |e| = rho: when a
stress pushes the error onto the envelope, eps and r of (25) explode, the demands of (26), (41), (47) climb to
~1e9 and the vehicle is lost. The supervisor re-opens the envelope before that. On axis i (x, y, z, phi, theta,
psi), when

* |e_i| > ``recover_ratio`` rho_i (default 0.95), or
* the channel driving axis i ((18): thrust for x, y, z, each torque for its own attitude axis) has been saturated
  without a break for ``saturation_s`` (default 0.5 s) and |e_i| > ``reopen_fraction`` rho_i,

it restarts (18)'s decay of that axis now, from the rho that puts |e_i| at ``reopen_fraction`` (default 0.5) of it:
R_i = |e_i| / reopen_fraction less (18)'s delta_u term, never narrower than before (``Envelope.reopen``). From there
rho_i decays again at the axis' own gamma towards rho_inf, so the prescribed performance comes back as the error
does. Each reopen is one recovery of that axis. The recovery acts on the step after the one that triggered it (that
step's setpoint is already saturated by (4)). Only a controller whose law runs through the envelope
(:class:`~offboard.control.types.EnvelopeRecovery`: SSNN-APPC, rbf, none) can recover; ft-do cannot (its envelope
is a monitor), so for it the supervisor only hands over.

**Hand-over.** When tracking is lost past hard limits, the supervisor hands the vehicle to the autopilot (the
service asks for its hold, PX4 HOLD / ArduPilot LOITER, or LAND; offline the run ends there). The limits, checked
in this order on the step's state (before its setpoint is sent):

* ``setpoint``: the controller's output is non-finite or beyond the [model] limits (4) (a backstop: the controllers
  already guard it, so this should never fire);
* ``tilt``: the vehicle's tilt from upright, acos(cos phi cos theta), is above ``max_tilt_rad``;
* ``geofence``: the vehicle is outside the [limits] geofence (relative to the mission origin) by more than
  ``geofence_margin_m``;
* ``position_error``: from ``arm_after_s`` on (the start-up transient is not judged), |p - p_d| >=
  ``max_position_error_m``. The defaults (1 m, 10 s) are [outcome]'s lost_threshold_m and settle_s, so a run the
  study would call lost is handed over at that moment instead.

The first hand-over is final: :meth:`Supervisor.step` returns it from then on and the caller must not send that
step's setpoint. The setpoints sent before it are all finite and within the limits (the ``setpoint`` check).

Use (the offline loop, and later the service's flight loop)::

    sup = make_supervisor(cfg, ctrl, origin_m)      # None when [supervisor] enabled = false
    ...
    out = ctrl.update(t, state, ref)
    handover = sup.step(t, state, ref, out)          # None: send the setpoint; else hand the vehicle over
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .config import Config, SupervisorConfig
from .control.types import AXES, AXIS_CHANNEL, ControlOutput, Controller, Reference, VehicleState

__all__ = ["Supervisor", "Handover", "SupervisionReport", "make_supervisor", "HANDOVER_KINDS"]

HANDOVER_KINDS = ("setpoint", "tilt", "geofence", "position_error")


@dataclass(frozen=True)
class Handover:
    """The supervisor's decision to give the vehicle to the autopilot: when, which limit, and why in words."""

    t_s: float
    kind: str  # one of HANDOVER_KINDS
    reason: str


@dataclass(frozen=True)
class SupervisionReport:
    """What a supervised run adds to summary.json (``offboard.runlog``)."""

    recoveries_per_axis: tuple[int, ...]  # AXES order
    handed_over_at_s: float | None
    handover_reason: str  # "" unless handed over: "<kind>: <words>"

    @property
    def recoveries(self) -> int:
        return int(sum(self.recoveries_per_axis))


class Supervisor:
    """Envelope recovery and hand-over (module docstring) for one controller on one flight.

    ``origin_m`` is the mission origin (paper frame), the geofence's reference point. ``ctrl`` may offer
    ``reopen_envelope`` (:class:`~offboard.control.types.EnvelopeRecovery`); without it only hand-over applies."""

    def __init__(self, cfg: Config, ctrl: Controller, origin_m=(0.0, 0.0, 0.0)):
        self.cfg: SupervisorConfig = cfg.supervisor
        self.ctrl = ctrl
        self.reopen = getattr(ctrl, "reopen_envelope", None)
        m, lim = cfg.model, cfg.limits
        self.thrust_max_N = float(m.thrust_max_N)
        self.torque_max_N_m = np.asarray(m.torque_max_N_m, dtype=float).copy()
        self.cos_max_tilt = math.cos(self.cfg.max_tilt_rad)
        margin = self.cfg.geofence_margin_m
        self.fence_lo_m = np.asarray(lim.geofence_min_m, dtype=float) - margin
        self.fence_hi_m = np.asarray(lim.geofence_max_m, dtype=float) + margin
        self.recoveries = np.zeros(len(AXES), dtype=np.int64)  # over the whole flight (the envelope's count resets)
        self._e = np.zeros(len(AXES))
        self._sat_since = np.full(4, math.nan)  # when each channel's current saturation began (NaN: not saturated)
        self.handover: Handover | None = None
        self.start(origin_m)

    def start(self, origin_m) -> None:
        """A (re)start of the flight at the mission origin ``origin_m``: saturation timers cleared. Call it after
        ``ctrl.reset()`` (the controller's envelope restarts with it); the flight's counts are kept."""
        self.origin_m = np.asarray(origin_m, dtype=float).reshape(3).copy()
        self._sat_since[:] = math.nan

    # ------------------------------------------------------------------------------------------------- per step

    def step(self, t_s: float, state: VehicleState, ref: Reference, out: ControlOutput) -> Handover | None:
        """Judge one controller step: the Handover if the vehicle must be handed over now (do not send this
        step's setpoint), else None (send it; a recovery may have re-opened envelopes for the next step)."""
        if self.handover is not None:
            return self.handover
        found = self._setpoint_problem(out) or self._flight_problem(t_s, state, ref)
        if found is not None:
            self.handover = Handover(float(t_s), found[0], found[1])
            return self.handover
        if self.reopen is not None:
            self._recover(t_s, out)
        return None

    def _setpoint_problem(self, out: ControlOutput) -> tuple[str, str] | None:
        f, tq = out.thrust_N, out.torque_N_m
        if not (math.isfinite(f) and 0.0 <= f <= self.thrust_max_N):
            return "setpoint", f"thrust {f!r} N is not in [0, {self.thrust_max_N:g}] N"
        if not (np.all(np.isfinite(tq)) and np.all(np.abs(tq) <= self.torque_max_N_m)):
            return "setpoint", f"torque {tq.tolist()!r} N m is beyond +-{self.torque_max_N_m.tolist()} N m"
        if not (np.all(np.isfinite(out.desired_euler_rad)) and np.all(np.isfinite(out.euler_rate_command_rad_s))):
            return "setpoint", "the attitude or rate command is not finite"
        return None

    def _flight_problem(self, t_s: float, state: VehicleState, ref: Reference) -> tuple[str, str] | None:
        c = self.cfg
        phi, theta = float(state.euler_rad[0]), float(state.euler_rad[1])
        cos_tilt = math.cos(phi) * math.cos(theta)
        if not cos_tilt >= self.cos_max_tilt:  # NaN too
            tilt = math.acos(max(-1.0, min(1.0, cos_tilt))) if math.isfinite(cos_tilt) else math.nan
            return "tilt", f"tilt {tilt:.3f} rad is above max_tilt_rad {c.max_tilt_rad:g}"
        p = state.position_m
        rel = p - self.origin_m
        if not (np.all(rel >= self.fence_lo_m) and np.all(rel <= self.fence_hi_m)):
            return "geofence", (f"position {_xyz(rel)} m (from the mission origin) is outside the [limits] geofence "
                                f"{_xyz(self.fence_lo_m)} .. {_xyz(self.fence_hi_m)} m (margin included)")
        if t_s >= c.arm_after_s:
            d = p - ref.position_m
            err = math.sqrt(float(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]))
            if not err < c.max_position_error_m:
                return "position_error", (f"position error {err:.3f} m reached max_position_error_m "
                                          f"{c.max_position_error_m:g} m")
        return None

    def _recover(self, t_s: float, out: ControlOutput) -> None:
        """Re-open each axis whose error is at the envelope or whose channel has stayed saturated too long."""
        c, ins, e = self.cfg, out.internals, self._e
        e[:3] = ins.position_error_m
        e[3:] = ins.attitude_error_rad
        ratio = np.abs(e) / ins.rho
        sat, since = out.saturated, self._sat_since
        long_sat = None
        if sat.any():
            for ch in range(4):
                if not sat[ch]:
                    since[ch] = math.nan
                elif math.isnan(since[ch]):
                    since[ch] = t_s
                elif t_s - since[ch] >= c.saturation_s:
                    long_sat = (long_sat or []) + [ch]
                    since[ch] = t_s  # the next trigger on this channel after another saturation_s
        else:
            since[:] = math.nan
        if long_sat is None and not ratio.max() > c.recover_ratio:
            return
        for i in range(len(AXES)):
            r = ratio[i]
            if not math.isfinite(r):
                continue
            if r > c.recover_ratio or (long_sat is not None and AXIS_CHANNEL[i] in long_sat
                                       and r > c.reopen_fraction):
                self.reopen(i, t_s, abs(float(e[i])) / c.reopen_fraction)
                self.recoveries[i] += 1

    # -------------------------------------------------------------------------------------------------- results

    def report(self) -> SupervisionReport:
        h = self.handover
        return SupervisionReport(tuple(int(n) for n in self.recoveries), None if h is None else h.t_s,
                                 "" if h is None else f"{h.kind}: {h.reason}")


def make_supervisor(cfg: Config, ctrl: Controller, origin_m=(0.0, 0.0, 0.0)) -> Supervisor | None:
    """The configured supervisor for ``ctrl``, or None when ``[supervisor] enabled = false``."""
    return Supervisor(cfg, ctrl, origin_m) if cfg.supervisor.enabled else None


def _xyz(v) -> str:
    return "(" + ", ".join(f"{float(x):.2f}" for x in v) + ")"
