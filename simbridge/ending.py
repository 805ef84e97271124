"""Where a flight ended after the service handed the vehicle back (issue 21, "the hold is flown").

When the vehicle leaves offboard control while armed (the service asked for its hold or LAND, or a failsafe did),
simbridge goes on flying the autopilot's behaviour for ``after_s`` of sim time, or until landed and disarmed: in
lockstep on its own clock once the stepping client has stopped (:meth:`simbridge.bridge.SimBridge._fly_hold`), in
real time on the wall clock as ever.
:class:`HoldWatch` follows that window on the true state and says how it ended:

* ``crashed``: a ground contact faster than ``crash_speed_m_s`` (the speed of the step before the contact);
* ``landed``: on the ground and disarmed;
* ``on_ground``: on the ground, armed (the window ended before the auto-disarm);
* ``hovering``: airborne, within ``hover_radius_m`` of the hand-over point and slower than ``HOVER_MAX_SPEED_M_S``;
* ``airborne``: airborne otherwise (drifting away, or not yet settled);
* ``retaken``: offboard control was entered again during the window (a service stepping the vehicle again).

The answer goes to ``--ending FILE`` (JSON) as soon as the window closes (and on exit if it never did, with
``window_complete`` false) and to the log. Positions are the paper frame's (x, y horizontal, z up, m).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

__all__ = ["HoldWatch", "HOVER_MAX_SPEED_M_S", "DEFAULT_AFTER_HANDOVER_S", "DEFAULT_HOVER_RADIUS_M",
           "DEFAULT_CRASH_SPEED_M_S"]

# OURS: 20 s of sim time: PX4's hold settles a 1-2 m/s hand-over in a few seconds, and LAND from the paper's 5-10 m
# at MPC_LAND_SPEED 0.7 m/s takes ~15 s; long enough to see either, short enough (~1 s of CPU in lockstep) to be on
DEFAULT_AFTER_HANDOVER_S = 20.0
# OURS: within 1 m of the hand-over point counts as caught (the hover criterion, "within N m")
DEFAULT_HOVER_RADIUS_M = 1.0
# OURS: issue 21's limit, "ground contact never above 1 m/s" (PX4 lands at MPC_LAND_SPEED 0.7 m/s, AP at 0.5 m/s)
DEFAULT_CRASH_SPEED_M_S = 1.0
# OURS: a hovering vehicle moves slower than this (m/s) at the end of the window
HOVER_MAX_SPEED_M_S = 0.3
GROUND_Z_M = 1e-6  # the plant's floor clamps z to 0.0 exactly at contact


class HoldWatch:
    """The window after a hand-over: :meth:`start` once, :meth:`observe` every plant step while :attr:`active`."""

    def __init__(self, after_s: float, hover_radius_m: float = DEFAULT_HOVER_RADIUS_M,
                 crash_speed_m_s: float = DEFAULT_CRASH_SPEED_M_S, path: Path | None = None, log=None):
        self.after_s = after_s
        self.hover_radius_m = hover_radius_m
        self.crash_speed_m_s = crash_speed_m_s
        self.path = path
        self.log = log or (lambda text: None)
        self.active = False  # the window is open
        self.started_at_s: float | None = None
        self.result: dict | None = None
        self.contacts: list[dict] = []
        self._prev_z = self._prev_v = None

    def start(self, t_s: float, scenario_t_s: float | None, x, mode: str, tilt_rad: float) -> None:
        if self.active or (self.result is not None and self.result["ending"] != "retaken"):
            return  # the first hand-over only (one retaken by offboard control does not count)
        self.result = None
        self.contacts = []
        self.active = True
        self.started_at_s = t_s
        self.scenario_started_at_s = scenario_t_s
        self.point = [float(v) for v in x[0:3]]
        self.mode = mode
        self.at_handover = {"speed_m_s": float(math.sqrt(x[3] ** 2 + x[4] ** 2 + x[5] ** 2)),
                            "vz_m_s": float(x[5]), "tilt_rad": float(tilt_rad), "height_m": float(x[2])}
        self.max_distance_m = 0.0
        self.min_height_m = float(x[2])
        self._prev_z, self._prev_v = float(x[2]), (float(x[3]), float(x[4]), float(x[5]))
        self.log(f"hand-over at t={t_s:.3f} s in {mode}: flying the autopilot's {mode} for at most "
                 f"{self.after_s:g} s of sim time (height {x[2]:.2f} m, speed {self.at_handover['speed_m_s']:.2f} m/s, "
                 f"tilt {math.degrees(tilt_rad):.1f} deg)")

    def observe(self, t_s: float, x) -> None:
        """One plant step of the window (``x``: the state after it, at ``t_s``)."""
        z = x[2]
        if z <= GROUND_Z_M and self._prev_z > GROUND_Z_M:
            vx, vy, vz = self._prev_v  # the floor zeroed the descent: the speed of the step before is the impact's
            self.contacts.append({"at_s": t_s, "vz_m_s": vz, "ground_speed_m_s": math.hypot(vx, vy),
                                  "speed_m_s": math.sqrt(vx * vx + vy * vy + vz * vz)})
        self._prev_z, self._prev_v = z, (x[3], x[4], x[5])
        p = self.point
        d = math.sqrt((x[0] - p[0]) ** 2 + (x[1] - p[1]) ** 2 + (z - p[2]) ** 2)
        if d > self.max_distance_m:
            self.max_distance_m = d
        if z < self.min_height_m:
            self.min_height_m = z

    def due(self, t_s: float, armed: bool, on_ground: bool) -> bool:
        """The window closes: its time is up, or the vehicle is on the ground and disarmed."""
        return t_s - self.started_at_s >= self.after_s - 1e-9 or (on_ground and not armed)

    def finish(self, t_s: float, x, armed: bool, on_ground: bool, complete: bool = True, retaken: bool = False) -> dict:
        """Close the window (once); returns the ending (:meth:`write` puts it in ``path``)."""
        if self.result is not None:
            return self.result
        self.active = False
        p = self.point
        dist = math.sqrt(sum((float(x[i]) - p[i]) ** 2 for i in range(3)))
        speed = math.sqrt(float(x[3]) ** 2 + float(x[4]) ** 2 + float(x[5]) ** 2)
        worst = max((c["speed_m_s"] for c in self.contacts), default=None)
        if worst is not None and worst > self.crash_speed_m_s:
            ending = "crashed"
        elif retaken:
            ending = "retaken"
        elif on_ground:
            ending = "landed" if not armed else "on_ground"
        elif dist <= self.hover_radius_m and speed < HOVER_MAX_SPEED_M_S:
            ending = "hovering"
        else:
            ending = "airborne"
        self.result = {
            "ending": ending, "window_complete": bool(complete), "mode": self.mode,
            "handed_over_at_s": self.started_at_s, "handed_over_at_scenario_s": self.scenario_started_at_s,
            "handover_point_m": p, "at_handover": self.at_handover,
            "ended_at_s": t_s, "flown_s": t_s - self.started_at_s, "after_handover_s": self.after_s,
            "end_position_m": [float(v) for v in x[0:3]], "end_speed_m_s": speed,
            "distance_from_handover_m": dist, "max_distance_from_handover_m": self.max_distance_m,
            "min_height_m": self.min_height_m, "armed": bool(armed), "on_ground": bool(on_ground),
            "ground_contacts": self.contacts, "max_contact_speed_m_s": worst,
            "rules": {"hover_radius_m": self.hover_radius_m, "hover_max_speed_m_s": HOVER_MAX_SPEED_M_S,
                      "crash_speed_m_s": self.crash_speed_m_s}}
        contact = "no ground contact" if worst is None else f"ground contact at {worst:.2f} m/s at most"
        self.log(f"after the hand-over: {ending} after {t_s - self.started_at_s:.2f} s in {self.mode}, "
                 f"{dist:.2f} m from the hand-over point (at most {self.max_distance_m:.2f} m), {contact}"
                 f"{'' if complete else ' (stopped before the window closed)'}")
        return self.result

    def write(self) -> str | None:
        """Write the ending to ``path``; an error message, or None."""
        if self.path is None or self.result is None:
            return None
        try:
            self.path.write_text(json.dumps(self.result, indent=1))
        except OSError as exc:
            return f"cannot write --ending {self.path}: {exc.strerror or exc}"
        return None
