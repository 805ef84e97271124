"""The follow guard (issue 23, item 5): the flight loop's use of :class:`~offboard.control.follow.FollowMonitor`.

With ``[follow] enabled`` and ``--output attitude`` it watches the attitude the vehicle achieves against the
attitude it was sent (its roll and pitch as the thrust direction sent, seen at the measured heading:
:func:`~offboard.model.frames.tilt_at_heading`), on the stock attitude loop's first-order response; with
``--output rates`` (or after the fall-back to rates) the body rates, on the rate loop's. When the vehicle stops
following:

* watching attitudes, ``fallback = "rates"``: from this step on the service sends body rates (the controller's own
  attitude loop output, hat z_a, which it computes at every step anyway), which PX4 and ArduPilot fly on their rate
  loops alone, past the attitude P gains; the guard then watches the rates;
* watching rates, or ``fallback = "handover"``: the vehicle is handed to the autopilot (hold), as the supervisor's
  hand-over does.

Each decision is said on the console (one line: which axis, the residual, the tolerance, since when) and kept for
summary.json's ``follow_monitor``.
"""

from __future__ import annotations

from ..config_guards import FollowConfig
from ..control.follow import FollowMonitor, FollowVerdict
from ..control.types import ControlOutput, VehicleState
from ..model.frames import tilt_at_heading
from .setpoints import OutputMode

__all__ = ["FollowGuard", "FALLBACK_ARM_S"]

# OURS: after the switch to rates the rate monitor judges from this long on (the switch's own transient: the rate
# loop takes over from the attitude loop's last rate setpoint), not the [follow] arm_after_s of a flight's start
FALLBACK_ARM_S = 0.5


class FollowGuard:
    """``step(t, state, out)`` once per control step, before the step's setpoint is encoded: None, or what to do
    now (``"rates"``: send body rates from this step on; ``"handover"``: send nothing more, hand over)."""

    def __init__(self, cfg: FollowConfig, mode: OutputMode):
        self.cfg = cfg
        self.mode = OutputMode(mode)
        self.active = bool(cfg.enabled) and self.mode is not OutputMode.TORQUE
        self.events: list[dict] = []
        self.peaks: dict[str, list[float]] = {}  # the largest |residual| judged per axis, per thing watched
        self.monitor: FollowMonitor | None = self._monitor(self.mode, cfg.arm_after_s) if self.active else None
        self._sent: tuple[float, float, float] | None = None

    def _monitor(self, mode: OutputMode, arm_s: float) -> FollowMonitor:
        c = self.cfg
        if mode is OutputMode.ATTITUDE:
            m = FollowMonitor(c.attitude_time_constant_s, c.attitude_tolerance_rad, c.persistence_s, c.leak_s,
                              arm_s, wrap_yaw=True, effort_fraction=c.effort_fraction)
        else:
            m = FollowMonitor(c.rate_time_constant_s, c.rate_tolerance_rad_s, c.persistence_s, c.leak_s, arm_s)
        self.peaks[mode.value] = m.peak
        return m

    def reset(self) -> None:
        """Offboard re-entered (a reset controller): the monitor starts again, arming delay included."""
        if self.monitor is not None:
            self.monitor.reset()
            self.monitor.arm_after_s = self.cfg.arm_after_s
        self._sent = None

    def step(self, t_s: float, state: VehicleState, out: ControlOutput) -> str | None:
        mon = self.monitor
        if mon is None:
            return None
        attitude = self.mode is OutputMode.ATTITUDE
        measured = state.euler_rad if attitude else state.euler_rate_rad_s
        sent = self._sent if self._sent is not None else measured
        if attitude and self._sent is not None:
            # the sent thrust direction at the measured heading: what the autopilot's loop turns the vehicle to
            # while its yaw is still off (docs/results/trust.md "Past the setpoint, and the heading")
            phi, theta = tilt_at_heading(sent[0], sent[1], sent[2], float(measured[2]))
            sent = (phi, theta, sent[2])
        verdict = mon.step(t_s, sent, measured, state.euler_rate_rad_s if attitude else None)
        if verdict is not None:
            return self._decide(verdict)
        u = out.desired_euler_rad if attitude else out.euler_rate_command_rad_s
        self._sent = (float(u[0]), float(u[1]), float(u[2]))
        return None

    def _decide(self, v: FollowVerdict) -> str:
        c, attitude = self.cfg, self.mode is OutputMode.ATTITUDE
        what, unit = ("attitude", "rad") if attitude else ("body rates", "rad/s")
        tau = (c.attitude_time_constant_s if attitude else c.rate_time_constant_s)[v.axis]
        action = "rates" if attitude and c.fallback == "rates" else "handover"
        reason = (f"the vehicle does not follow its {what} setpoints: {FollowMonitor.AXES[v.axis]} is "
                  f"{v.residual:+.3f} {unit} off its inner loop's first-order response (tau {tau:g} s), beyond "
                  f"the {v.tolerance:g} {unit} tolerance since t={v.since_s:.3f}s ({v.t_s - v.since_s:.3f} s)")
        self.events.append({"t_s": v.t_s, "watched": self.mode.value, "axis": FollowMonitor.AXES[v.axis],
                            "residual": v.residual, "tolerance": v.tolerance, "since_s": v.since_s,
                            "action": action, "reason": reason})
        if action == "rates":
            self.mode = OutputMode.RATES
            self.monitor = self._monitor(OutputMode.RATES, FALLBACK_ARM_S)
            self._sent = None
        else:
            self.monitor = None
        return action

    @property
    def reason(self) -> str:
        return self.events[-1]["reason"] if self.events else ""

    def report(self) -> dict:
        """summary.json's ``follow_monitor``."""
        peak = {k: dict(zip(FollowMonitor.AXES, v)) for k, v in self.peaks.items()}
        return {"enabled": self.active, "watching": self.mode.value if self.monitor is not None else None,
                "events": list(self.events), "fell_back_to_rates": any(e["action"] == "rates" for e in self.events),
                "handed_over": any(e["action"] == "handover" for e in self.events),
                "peak_residual": peak}
