"""The built-in missions, by name: ``paper`` (today's flight), ``hover``, ``figure8``, ``square``.

Apart from ``paper`` (the paper's scenario in its absolute coordinates), each is relative to where the vehicle is
when the mission starts: it takes off to ``ALTITUDE_M`` above that point, flies, and ends with ``land``.

The numbers are ours, chosen to suit a real 2 kg quadrotor and the paper's frame alike:

* ``ALTITUDE_M`` 2.5 m: clear of ground effect (it fades within about two rotor diameters, under 1 m on a 2 kg
  frame), low enough for a first field or SITL flight.
* ``SPEED_M_S`` 2 m/s and ``ACCEL_M_S2`` 2 m/s^2 for the smoothing: the acceleration tilts the vehicle at most
  atan(2 / 9.81) = 11.5 deg and needs at most (g + 2) / g = 1.2 times the hover thrust, i.e. 23.6 N for the
  paper's 2 kg model, inside its 30 N limit, and little for a real quad (thrust/weight about 2).
* ``figure8``: Gerono's proportion (half as wide as long), 8 m x 4 m, the paper's (64) figure (16 m x 8 m) at
  half scale; 1.5 m/s at the crossing (the fastest point) asks 0.6 m/s^2 at most once cruising, 24 s a lap.
* ``square``: 4 m sides with 2 s hovers at the corners, so the corner stops are seen on their own.
"""

from __future__ import annotations

from .segments import Figure8, Goto, Hover, Land, Mission, PaperSegment, Takeoff

__all__ = ["BUILTIN_NAMES", "builtin_mission", "ALTITUDE_M", "SPEED_M_S", "ACCEL_M_S2"]

ALTITUDE_M = 2.5
SPEED_M_S = 2.0
ACCEL_M_S2 = 2.0
PAPER_DURATION_S = 60.0  # Section IV: 60 s


def _paper() -> Mission:
    """Today's flight: (64) from t = 0 in absolute coordinates, no lead-in (the scenario's 1.4 m offset), 60 s."""
    return Mission((PaperSegment(PAPER_DURATION_S, lead_in=False), Land()), name="paper", origin="absolute",
                   yaw_rad=0.0, max_speed_m_s=SPEED_M_S, max_accel_m_s2=ACCEL_M_S2)


def _hover() -> Mission:
    return Mission((Takeoff(ALTITUDE_M), Hover(10.0), Land()), name="hover", max_speed_m_s=SPEED_M_S,
                   max_accel_m_s2=ACCEL_M_S2)


def _figure8() -> Mission:
    return Mission((Takeoff(ALTITUDE_M), Figure8((0.0, 0.0, ALTITUDE_M), half_length_m=4.0, half_width_m=2.0,
                                                 speed_m_s=1.5, laps=2.0), Hover(2.0), Land()),
                   name="figure8", max_speed_m_s=SPEED_M_S, max_accel_m_s2=ACCEL_M_S2)


def _square() -> Mission:
    corners = ((4.0, 0.0), (4.0, 4.0), (0.0, 4.0), (0.0, 0.0))
    legs = []
    for x, y in corners:
        legs += [Goto((x, y, ALTITUDE_M)), Hover(2.0)]
    return Mission((Takeoff(ALTITUDE_M), *legs, Land()), name="square", max_speed_m_s=SPEED_M_S,
                   max_accel_m_s2=ACCEL_M_S2)


_BUILTINS = {"paper": _paper, "hover": _hover, "figure8": _figure8, "square": _square}
BUILTIN_NAMES = tuple(_BUILTINS)


def builtin_mission(name: str) -> Mission:
    """The built-in mission ``name`` (one of ``BUILTIN_NAMES``); KeyError naming the choices otherwise."""
    try:
        return _BUILTINS[name]()
    except KeyError:
        raise KeyError(f"no built-in mission {name!r}; built-ins: {', '.join(BUILTIN_NAMES)}") from None
