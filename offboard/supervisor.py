"""The supervisor: graceful degradation between the controller and the vehicle (issue 9; OURS, the paper has none).

It sits outside the pure maths (docs/design.md §2): after every controller step, before the setpoint goes out, it looks at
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
(:class:`~offboard.control.types.EnvelopeRecovery`: SSNN-APPC, rbf, none) can recover; ft-do and px4-pos cannot
(their envelopes are monitors), so for them the supervisor only hands over.

**Hand-over.** When tracking is lost past hard limits, the supervisor hands the vehicle to the autopilot (the
service asks for its hold, PX4 HOLD / ArduPilot BRAKE (``[service] ardupilot_hold``), or LAND; offline the run
ends there). The limits, checked in this order on the step's state (before its setpoint is sent):

* ``setpoint``: the controller's output is non-finite or beyond the [model] limits (4) (a backstop: the controllers
  already guard it, so this should never fire);
* ``tilt``: the vehicle's tilt from upright, acos(cos phi cos theta), is above ``max_tilt_rad`` (90 deg: on its
  side, its thrust holds no height; configs/paper.toml says why not 60 deg);
* ``geofence``: the vehicle is outside the [limits] geofence (relative to the mission origin) by more than
  ``geofence_margin_m``;
* ``position_error``: |p - p_d| >= ``max_position_error_m``, from ``arm_after_s`` on. The defaults are 1.5 m and 10
  s (issue 21: below [outcome]'s 2 m lost_threshold_m, so a hand-over is no longer the loss renamed; before, both
  were 1 m). The first half of the start-up is judged only against ``startup_max_position_error_m``; over the
  second half the limit carries an allowance that comes down linearly to 0 at ``arm_after_s``
  (:mod:`offboard.control.startup_allowance`), so a run that leaves the path late in the start-up is handed over
  then, not at the instant the loss is judged. Before ``arm_after_s`` the limit is never above
  ``startup_max_position_error_m`` (3 m, below [outcome]'s 4 m start-up loss as 1.5 m is below its 2 m).

With the Simplex switch on (``offboard.control.simplex``) the APPC hands the vehicle to px4-pos first; these limits
are then reached only once px4-pos too has failed. Envelope recovery acts only while the APPC flies
(``envelope_flying``). Every judged step is also counted against the un-widened envelope (18) (no re-open:
:func:`count_unwidened`, summary.json ``envelope_violations_unwidened``).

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
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from .config import Config, SupervisorConfig
from .control.bundles import FlatEntry, floats
from .control.envelope import rho_of
from .control.startup_allowance import new_startup_state, startup_limit_m
from .control.types import AXES, AXIS_CHANNEL, ControlOutput, Controller, Reference, VehicleState
from .jit import njit
from .supervision import SupervisionReport

__all__ = ["Supervisor", "Handover", "SupervisionReport", "make_supervisor", "channels_sent", "HANDOVER_KINDS",
           "Verdict", "JudgedStep", "JudgeState", "JudgeLimits", "judge"]


@dataclass(frozen=True)
class Handover:
    """The supervisor's decision to give the vehicle to the autopilot: when, which limit, and why in words."""

    t_s: float
    kind: str  # one of HANDOVER_KINDS
    reason: str


class Verdict(IntEnum):
    """What :func:`judge` found: nothing, or the hand-over limit broken (HANDOVER_KINDS, in the order checked)."""

    NONE = 0
    SETPOINT = 1
    TILT = 2
    GEOFENCE = 3
    POSITION_ERROR = 4

    @property
    def kind(self) -> str:
        """The limit's name in HANDOVER_KINDS ("" for NONE)."""
        return "" if self is Verdict.NONE else self.name.lower()


HANDOVER_KINDS = tuple(v.kind for v in Verdict if v is not Verdict.NONE)  # setpoint, tilt, geofence, position_error
# the verdicts as the compiled kernel returns them (plain ints)
_NONE, _SETPOINT, _TILT, _GEOFENCE, _POSITION_ERROR = (int(v) for v in Verdict)


class JudgedStep(NamedTuple):
    """The step's arrays that :func:`judge` reads (new ones each step: passed flat at each call, in this order, by
    :meth:`Supervisor.step`)."""

    position_m: np.ndarray  # the vehicle's (3), paper frame
    euler_rad: np.ndarray  # its attitude (3)
    reference_m: np.ndarray  # p_d (3)
    torque_N_m: np.ndarray  # the controller's output (3)
    euler_cmd_rad: np.ndarray  # its attitude command (3)
    rate_cmd_rad_s: np.ndarray  # its rate command (3)
    e_pos_m: np.ndarray  # the position error of its envelope (3)
    e_att_rad: np.ndarray  # the attitude error (3)
    rho: np.ndarray  # the envelope (6, AXES order)
    saturated: np.ndarray  # (4, bool) the channels saturated and sent


class JudgeState(NamedTuple):
    """What :func:`judge` keeps between steps (the supervisor's arrays, advanced in place)."""

    sat_since: np.ndarray  # (4) s: when each channel's unbroken saturation began, NaN if it is not saturated
    targets: np.ndarray  # (6) the rho each axis asks to be re-opened to
    origin_m: np.ndarray  # (3) the mission origin, the geofence's reference point
    startup: np.ndarray  # (3) the start-up allowance's state (offboard.control.startup_allowance)


class JudgeLimits(NamedTuple):
    """The flight's limits (fixed while it lasts): [model] (4), [limits] geofence, [supervisor]."""

    thrust_max_N: float
    torque_max_N_m: tuple[float, ...]  # (3)
    cos_max_tilt: float
    fence_lo_m: tuple[float, ...]  # (3) relative to the origin, the margin included
    fence_hi_m: tuple[float, ...]  # (3)
    arm_after_s: float
    max_position_error_m: float
    startup_max_position_error_m: float  # the cap on the start-up's limit (allowance included), before arm_after_s
    recover_ratio: float
    reopen_fraction: float
    saturation_s: float


@njit
def judge(t: float, thrust: float, recover: bool, step: JudgedStep, st: JudgeState,
          lim: JudgeLimits) -> tuple[int, float, int]:
    """One step's verdict (module docstring), compiled: (limit, value, mask).

    ``limit`` is a :class:`Verdict` (as an int), ``value`` what broke it (the tilt in rad, the position error in m;
    else 0). Without a hand-over and with ``recover``, bit i of ``mask`` asks to re-open axis i to
    ``st.targets[i]``; ``st.sat_since`` is advanced in place."""
    torque, euler_cmd, rate_cmd, torque_max = step.torque_N_m, step.euler_cmd_rad, step.rate_cmd_rad_s, \
        lim.torque_max_N_m
    ok = math.isfinite(thrust) and 0.0 <= thrust <= lim.thrust_max_N
    for i in range(3):
        ok = ok and math.isfinite(torque[i]) and abs(torque[i]) <= torque_max[i] and math.isfinite(euler_cmd[i]) \
            and math.isfinite(rate_cmd[i])
    if not ok:
        return _SETPOINT, 0.0, 0
    eul = step.euler_rad
    cos_tilt = math.cos(eul[0]) * math.cos(eul[1])
    if not cos_tilt >= lim.cos_max_tilt:  # NaN too
        return _TILT, math.acos(max(-1.0, min(1.0, cos_tilt))) if math.isfinite(cos_tilt) else math.nan, 0
    pos, p_d, origin, fence_lo, fence_hi = step.position_m, step.reference_m, st.origin_m, lim.fence_lo_m, \
        lim.fence_hi_m
    inside, err2 = True, 0.0
    for i in range(3):
        rel = pos[i] - origin[i]
        inside = inside and fence_lo[i] <= rel <= fence_hi[i]
        d = pos[i] - p_d[i]
        err2 += d * d
    if not inside:
        return _GEOFENCE, 0.0, 0
    err = math.sqrt(err2)
    limit = startup_limit_m(t, err, lim.max_position_error_m, lim.startup_max_position_error_m, lim.arm_after_s,
                            st.startup)
    if not err < limit:
        return _POSITION_ERROR, err, 0
    if not recover:
        return _NONE, 0.0, 0
    return _NONE, 0.0, _reopen_mask(t, step, st, lim)


@njit
def _reopen_mask(t: float, step: JudgedStep, st: JudgeState, lim: JudgeLimits) -> int:
    """Bit i: re-open axis i to ``st.targets[i]`` (module docstring); advances ``st.sat_since``."""
    saturated, sat_since, targets = step.saturated, st.sat_since, st.targets
    long_sat = 0  # bit per channel: saturated without a break for saturation_s
    for c in range(4):
        if not saturated[c]:
            sat_since[c] = math.nan
        elif math.isnan(sat_since[c]):
            sat_since[c] = t
        elif t - sat_since[c] >= lim.saturation_s:
            long_sat |= 1 << c
            sat_since[c] = t  # the next trigger on this channel after another saturation_s
    mask = 0
    e_pos, e_att, rho, reopen_fraction = step.e_pos_m, step.e_att_rad, step.rho, lim.reopen_fraction
    for i in range(6):
        e = e_pos[i] if i < 3 else e_att[i - 3]
        ratio = abs(e) / rho[i]
        ch = AXIS_CHANNEL[i]
        if math.isfinite(ratio) and (ratio > lim.recover_ratio or ((long_sat >> ch) & 1 and ratio > reopen_fraction)):
            mask |= 1 << i
            targets[i] = abs(e) / reopen_fraction
    return mask


_JUDGE = FlatEntry(judge, per_call=("step",))


@njit
def count_unwidened(t: float, e_pos: np.ndarray, e_att: np.ndarray, delta_u: np.ndarray, env: np.ndarray,
                    counts: np.ndarray) -> None:
    """Issue 21: count a step against the envelope (18)/(20) as the paper has it, never re-opened: rho_i(t) from
    rho_0 at t = 0 with the delta_u term of the step's controller (0 where it has none or it is non-finite).
    ``env`` rows: rho0, rho_inf, gamma, k1, k2, beta_lo, beta_hi (6 each); ``counts`` (6) advanced in place."""
    for i in range(6):
        e = e_pos[i] if i < 3 else e_att[i - 3]
        ch = AXIS_CHANNEL[i]
        du = delta_u[ch] if math.isfinite(delta_u[ch]) else 0.0
        rho = rho_of(t, du, env[0, i], env[1, i], env[2, i], env[3, i], env[4, i])
        if not (-env[5, i] * rho < e < env[6, i] * rho):
            counts[i] += 1


def warm_up(cfg: Config, ctrl: Controller) -> None:
    """Compile :func:`judge` (or load it from numba's cache) by judging one hovering step of ``ctrl``, then reset
    ``ctrl``: with ``[supervisor] enabled`` the first judged step of a flight must not pay for a compile (issue 11).
    Pure: no I/O but numba's cache."""
    state, ref = VehicleState(), Reference()
    state.position_m[:] = ref.position_m[:] = (0.0, 0.0, 1.0)
    Supervisor(cfg, ctrl).step(0.0, state, ref, ctrl.update(0.0, state, ref))
    ctrl.reset()


class Supervisor:
    """Envelope recovery and hand-over (module docstring) for one controller on one flight.

    ``origin_m`` is the mission origin (paper frame), the geofence's reference point. ``ctrl`` may offer
    ``reopen_envelope`` (:class:`~offboard.control.types.EnvelopeRecovery`); without it only hand-over applies."""

    def __init__(self, cfg: Config, ctrl: Controller, origin_m=(0.0, 0.0, 0.0),
                 channels_sent: tuple[bool, bool, bool, bool] = (True, True, True, True)):
        """``channels_sent`` (thrust, roll, pitch, yaw torque): the channels whose saturation reaches the vehicle.
        In the service's ``attitude`` and ``rates`` outputs only the thrust is sent (the autopilot flies the
        attitude), so the controller's own torque saturation is not a loss of authority and triggers nothing."""
        self.cfg: SupervisorConfig = cfg.supervisor
        self._sent = np.asarray(channels_sent, dtype=bool).reshape(4)
        self._all_sent = bool(self._sent.all())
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
        ev = cfg.envelope
        self._env = np.array([ev.rho0, ev.rho_inf, ev.gamma_1_s, ev.k1, ev.k2, ev.beta_lower, ev.beta_upper],
                             dtype=float)
        self.violations_unwidened = np.zeros(len(AXES), dtype=np.int64)
        self._targets = np.zeros(len(AXES))  # the rho each axis asks to be re-opened to (judge)
        self._sat_since = np.full(4, math.nan)  # when each channel's current saturation began (NaN: not saturated)
        self._startup = new_startup_state()  # the start-up allowance's (offboard.control.startup_allowance)
        self.origin_m = np.zeros(3)  # the mission origin (paper frame), set by start()
        self.handover: Handover | None = None
        self.start(origin_m)
        c = self.cfg
        self._judge = _JUDGE.bind(
            st=JudgeState(sat_since=self._sat_since, targets=self._targets, origin_m=self.origin_m,
                          startup=self._startup),
            lim=JudgeLimits(thrust_max_N=self.thrust_max_N, torque_max_N_m=floats(self.torque_max_N_m),
                            cos_max_tilt=self.cos_max_tilt, fence_lo_m=floats(self.fence_lo_m),
                            fence_hi_m=floats(self.fence_hi_m), arm_after_s=float(c.arm_after_s),
                            max_position_error_m=float(c.max_position_error_m),
                            startup_max_position_error_m=float(c.startup_max_position_error_m),
                            recover_ratio=float(c.recover_ratio),
                            reopen_fraction=float(c.reopen_fraction), saturation_s=float(c.saturation_s)))

    def start(self, origin_m) -> None:
        """A (re)start of the flight at the mission origin ``origin_m`` (offboard entry, or re-entry with a reset
        controller, whose envelope restarts with it): saturation timers cleared, the flight's counts kept."""
        self.origin_m[:] = np.asarray(origin_m, dtype=float).reshape(3)  # (in place: judge's state holds it)
        self._sat_since[:] = math.nan
        self._startup[:] = math.nan

    # ------------------------------------------------------------------------------------------------- per step

    def step(self, t_s: float, state: VehicleState, ref: Reference, out: ControlOutput) -> Handover | None:
        """Judge one controller step: the Handover if the vehicle must be handed over now (do not send this
        step's setpoint), else None (send it; a recovery may have re-opened envelopes for the next step)."""
        if self.handover is not None:
            return self.handover
        ins, j = out.internals, self._judge
        count_unwidened(t_s, ins.position_error_m, ins.attitude_error_rad, ins.delta_u, self._env,
                        self.violations_unwidened)
        recover = self.reopen is not None and getattr(self.ctrl, "envelope_flying", True)
        # JudgedStep's fields, in its order, passed flat: a NamedTuple built here each step costs more than judge
        limit, value, mask = j.call(
            t_s, out.thrust_N, recover, state.position_m, state.euler_rad, ref.position_m, out.torque_N_m,
            out.desired_euler_rad, out.euler_rate_command_rad_s, ins.position_error_m, ins.attitude_error_rad,
            ins.rho, out.saturated if self._all_sent else out.saturated & self._sent, *j.args)
        if limit:
            kind = Verdict(limit).kind
            self.handover = Handover(float(t_s), kind, self._why(kind, value, state, out, float(t_s)))
            return self.handover
        if mask:
            for i in range(len(AXES)):
                if (mask >> i) & 1:
                    self.reopen(i, t_s, float(self._targets[i]))
                    self.recoveries[i] += 1
        return None

    def _why(self, kind: str, value: float, state: VehicleState, out: ControlOutput, t_s: float) -> str:
        """The hand-over's reason in words (only when it happens)."""
        c = self.cfg
        if kind == "tilt":
            return f"tilt {value:.3f} rad is above max_tilt_rad {c.max_tilt_rad:g}"
        if kind == "position_error":
            if t_s < c.arm_after_s:
                return (f"position error {value:.3f} m in the start-up (before arm_after_s {c.arm_after_s:g} s) "
                        f"reached its limit, max_position_error_m {c.max_position_error_m:g} m with the start-up "
                        f"allowance, at most startup_max_position_error_m {c.startup_max_position_error_m:g} m")
            return f"position error {value:.3f} m reached max_position_error_m {c.max_position_error_m:g} m"
        if kind == "geofence":
            return (f"position {_xyz(state.position_m - self.origin_m)} m (from the mission origin) is outside the "
                    f"[limits] geofence {_xyz(self.fence_lo_m)} .. {_xyz(self.fence_hi_m)} m (margin included)")
        return (f"the controller's output is non-finite or beyond the limits (4): thrust {out.thrust_N!r} N (max "
                f"{self.thrust_max_N:g}), torque {out.torque_N_m.tolist()!r} N m (max "
                f"{self.torque_max_N_m.tolist()}), attitude command {out.desired_euler_rad.tolist()!r} rad, rate "
                f"command {out.euler_rate_command_rad_s.tolist()!r} rad/s")

    # -------------------------------------------------------------------------------------------------- results

    def report(self) -> SupervisionReport:
        h = self.handover
        return SupervisionReport(tuple(int(n) for n in self.recoveries), None if h is None else h.t_s,
                                 "" if h is None else f"{h.kind}: {h.reason}",
                                 tuple(int(n) for n in self.violations_unwidened))


def channels_sent(output: str) -> tuple[bool, bool, bool, bool]:
    """The channels (thrust, roll, pitch, yaw torque) whose saturation reaches the vehicle in ``output``: all four
    in ``torque``; in ``attitude`` and ``rates`` only the thrust (the autopilot flies the attitude)."""
    torque = output == "torque"
    return (True, torque, torque, torque)


def make_supervisor(cfg: Config, ctrl: Controller, origin_m=(0.0, 0.0, 0.0),
                    output: str | None = None) -> Supervisor | None:
    """The configured supervisor for ``ctrl`` flying ``output`` (default ``[scenario] output``), or None when
    ``[supervisor] enabled = false``. Offline and over MAVLink alike, only the sent channels' saturation counts."""
    if not cfg.supervisor.enabled:
        return None
    return Supervisor(cfg, ctrl, origin_m, channels_sent(output if output is not None else cfg.scenario.output))


def _xyz(v) -> str:
    return "(" + ", ".join(f"{float(x):.2f}" for x in v) + ")"
