"""The translational disturbance observed from the flight and fed forward into (47)'s thrust vector: OURS, pure math.

Why (docs/results/stock-loops.md "After the jump"): through an autopilot's own attitude loop (PX4 MC_ROLL_P 4 1/s,
~0.25-0.3 s of attitude lag) the position loop cannot be stiff, so the position floors rho_inf of (18) stay at
1.0 m, and after the t = 30 s jump of (65) (|d_v| up to 6 m/s^2 at 0.2-0.8 rad/s) what the feedback leaves is
~0.5 m. The SSNN's hat D of (45) follows d_v in shape but at ~30 % of its size (its input is the tracking error,
which the wide envelope keeps small), and nothing saturates after 40 s. This observer estimates the whole d_v from
what the vehicle does, not from the tracking error, and (47) subtracts it as well:

    u_p = [(47)] - (hat d + T_lead d hat d/dt)

Observer: a linear extended-state observer (ESO) per world axis, of the model the plant obeys (1):
    v_dot = (tau_f / m) b_3(Theta) - g e_z + d,   d: everything else (d_v of (65), drag, a thrust-scale error)
with the states z1 -> v, z2 -> d, z3 -> d_dot (d extended by its derivative), observer error e = v - z1:
    z1_dot = (tau_f / m) b_3 - g e_z + z2 + 3 w e,   z2_dot = z3 + 3 w^2 e,   z3_dot = w^3 e
the gains placing all three observer poles at -w (bandwidth parameterisation): Z. Gao, "Scaling and
bandwidth-parameterization based controller tuning", Proc. American Control Conference 2003, pp. 4989-4996
(the linear ESO and its gains from one bandwidth); J. Han, "From PID to active disturbance rejection control",
IEEE Trans. Ind. Electron. 56(3), 2009, pp. 900-906 (the extended state: the total disturbance as a state). b_3 is the body z axis of the *measured* attitude and tau_f
the thrust the controller sent the step before: the thrust vector the vehicle really has, so the estimate does not
absorb the inner loop's lag (an observer driven by the commanded vector would, and would close a loop around it).
Discretisation: explicit Euler at the controller's step (w dt = 0.01 at 10 rad/s, 1 ms); z1 starts at the first
measured v, z2 = z3 = 0.

The lead T_lead: the thrust vector sent now is the one the vehicle reaches ~T_lead later (the inner loop's
attitude lag), so the disturbance fed forward is the one predicted for then, hat d + T_lead d hat d/dt (the
first-order prediction a Smith predictor makes for a lag T_lead). With w = 0 the observer is off and (47) is the
paper's, bit for bit.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..jit import njit

__all__ = ["AccelerationObserver", "ObserverParams", "observer_step"]


class ObserverParams(NamedTuple):
    """The observer's constants (a value bundle)."""

    w: float  # bandwidth (rad/s): all three poles at -w
    mass: float  # kg
    g: float  # m/s^2
    lead_s: float  # T_lead (s)


@njit
def observer_step(z: np.ndarray, v: np.ndarray, euler: np.ndarray, thrust_N: float, dt: float,
                  par: ObserverParams, out: np.ndarray) -> None:
    """One ESO step (module docstring) per world axis: ``z`` (3, 3) rows z1, z2, z3 updated in place from the
    measured velocity ``v`` (m/s), Euler angles (rad, ZYX) and the thrust sent the step before (N); writes the
    feed-forward hat d + lead d hat d/dt (m/s^2) into ``out``. A non-finite input leaves z as it is."""
    w, mass, g, lead_s = par.w, par.mass, par.g, par.lead_s
    phi, theta, psi = euler[0], euler[1], euler[2]
    if not (math.isfinite(phi) and math.isfinite(theta) and math.isfinite(psi) and math.isfinite(thrust_N)
            and math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])):
        for i in range(3):
            out[i] = z[1, i] + lead_s * z[2, i]
        return
    cf, sf, ct, st, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(psi), \
        math.sin(psi)
    a = thrust_N / mass
    b3 = (cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf)  # body z in the world frame, (38)'s Xi
    l1, l2, l3 = 3.0 * w, 3.0 * w * w, w * w * w
    for i in range(3):
        e = v[i] - z[0, i]
        accel = a * b3[i] - (g if i == 2 else 0.0)
        z0 = z[0, i] + dt * (accel + z[1, i] + l1 * e)
        z1 = z[1, i] + dt * (z[2, i] + l2 * e)
        z[2, i] += dt * (l3 * e)
        z[0, i], z[1, i] = z0, z1
        out[i] = z[1, i] + lead_s * z[2, i]


class AccelerationObserver:
    """The ESO of the module docstring with its state; ``step`` returns the feed-forward (m/s^2, world frame)."""

    def __init__(self, bandwidth_rad_s: float, lead_s: float, mass_kg: float, g_m_s2: float):
        self.params = ObserverParams(float(bandwidth_rad_s), float(mass_kg), float(g_m_s2), float(lead_s))
        self.z = np.zeros((3, 3))
        self.feedforward = np.zeros(3)
        self._started = False

    def reset(self) -> None:
        self.z[:] = 0.0
        self.feedforward[:] = 0.0
        self._started = False

    def step(self, dt: float, velocity_m_s: np.ndarray, euler_rad: np.ndarray, thrust_N: float) -> np.ndarray:
        """One step with the measured velocity and attitude and the thrust sent the step before; the first call
        only starts z1 at the velocity (no thrust sent yet)."""
        if not self._started:
            if np.all(np.isfinite(velocity_m_s)):
                self.z[0] = velocity_m_s
                self._started = True
            return self.feedforward
        observer_step(self.z, velocity_m_s, euler_rad, float(thrust_N), dt, self.params, self.feedforward)
        return self.feedforward
