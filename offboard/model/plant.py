"""The quadrotor plant, eq. (1)-(4): the one model used by the offline simulation and by ``simbridge``.

State vector (paper frame, docs/design.md §4), 12 floats::

    x = [p (3, m), v (3, m/s), Theta = (phi, theta, psi) (3, rad), omega = dTheta/dt (3, rad/s)]

Inputs are the demanded total thrust tau_f (N) and torques tau_omega (N m); the plant applies the saturation (4)
itself, so a caller can never exceed the authority. With ``motor_time_constant_s`` > 0 (OURS, an airframe's motors;
the paper's plant has none) the saturated inputs then pass a first-order lag (its state advanced exactly over the
step with the input held, starting at the first input), whose new value acts over the step. ``lumped_disturbance``
(the D of (44)) stays that of the paper's lag-free plant. With ``rotor_layout`` "x" or "plus" (OURS, an airframe's
rotors, ``rotors.py``) the box (4) gives way to four rotors: the demand is allocated to them, each saturates, the lag
acts on each rotor's command and a thrust curve maps it to thrust. Integration: classic RK4 with the inputs held over the step
(zero-order hold) and the external disturbance sampled at the RK4 stage times.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import ModelParams
from ..jit import compiled_entry, njit
from .rotors import effectiveness, rotor_step
from .scenario import Disturbance, NoDisturbance

_empty = np.empty  # (a global: the fused step allocates the new state every step)


def _state_vector(x) -> np.ndarray:
    """``x`` as the plant's state array: 12 float64 in C order (a copy if it is not one already)."""
    a = np.ascontiguousarray(x, dtype=float)
    if a.shape != (12,):
        raise ValueError(f"plant state must have 12 entries, got shape {a.shape}")
    return a

__all__ = ["PlantParams", "QuadrotorPlant", "plant_derivative", "rotor_speed_residual"]


@dataclass(frozen=True)
class PlantParams:
    """Numbers the kernels need, flattened from :class:`ModelParams`."""

    mass_kg: float
    gravity_m_s2: float
    inertia_kg_m2: np.ndarray  # [Jx, Jy, Jz]
    drag_position: np.ndarray  # K_p
    drag_attitude: np.ndarray  # K_a
    rotor_inertia_kg_m2: float  # J_r
    thrust_max_N: float
    torque_max_N_m: np.ndarray
    mixer_inverse: np.ndarray  # 4x4: [tau_f, tau_phi, tau_theta, tau_psi] -> rotor speeds squared, from (2)
    motor_time_constant_s: float = 0.0  # first-order actuator lag (OURS); 0 = none
    # the rotors behind (4) (OURS, ``rotors.py``): None = the paper's box on the four channels
    rotor_layout: str = "none"
    rotor_B: np.ndarray | None = None  # effectiveness, [tau_f, tau (3)] = B T (4 rotors)
    rotor_B_inv: np.ndarray | None = None
    rotor_thrust_max_N: float = 0.0  # per rotor: thrust_max_N / 4
    rotor_lever_m: float = 0.0  # arm_length_m
    rotor_yaw_moment_N_m_per_N: float = 0.0  # yaw_coeff_c / thrust_coeff_b
    rotor_thrust_curve: np.ndarray | None = None  # [c0, c1, c2] of T / T_max in the command u
    thrust_model_factor: float = 0.0  # what the mixer assumes: (1 - f) u + f u^2

    @property
    def rotors(self) -> bool:
        return self.rotor_layout != "none"

    @classmethod
    def from_model(cls, m: ModelParams) -> "PlantParams":
        b, c, arm = m.thrust_coeff_b, m.yaw_coeff_c, m.arm_length_m
        mixer = np.array([  # eq. (2): rows tau_f, tau_phi, tau_theta, tau_psi; columns omega_1^2 .. omega_4^2
            [b, b, b, b],
            [-arm * b, 0.0, arm * b, 0.0],
            [0.0, -arm * b, 0.0, arm * b],
            [-c, c, -c, c],
        ])
        rotor = {}
        if m.rotor_layout != "none":
            k_m = m.yaw_coeff_c / m.thrust_coeff_b
            B = effectiveness(m.rotor_layout, m.arm_length_m, k_m)
            rotor = dict(rotor_layout=m.rotor_layout, rotor_B=B, rotor_B_inv=np.linalg.inv(B),
                         rotor_thrust_max_N=float(m.thrust_max_N) / 4.0, rotor_lever_m=float(m.arm_length_m),
                         rotor_yaw_moment_N_m_per_N=float(k_m),
                         rotor_thrust_curve=np.array(m.rotor_thrust_curve, float),
                         thrust_model_factor=float(m.thrust_model_factor))
        return cls(m.mass_kg, m.gravity_m_s2, np.array(m.inertia_kg_m2, float), np.array(m.drag_position_K_N_s_m,
                   float), np.array(m.drag_attitude_K_N_m_s, float), m.rotor_inertia_kg_m2, m.thrust_max_N,
                   np.array(m.torque_max_N_m, float), np.linalg.inv(mixer), float(m.motor_time_constant_s), **rotor)


@njit
def rotor_speed_residual(tau_f: float, tau: np.ndarray, mixer_inverse: np.ndarray) -> float:
    """omega_bar of (1): the residual rotor speed omega_4 + omega_3 - omega_2 - omega_1 (rad/s).

    The paper writes F_4 + F_3 - F_2 - F_1 and calls it a bounded disturbance; the gyroscopic term needs rotor
    speeds, which we recover from the (saturated) inputs by inverting (2). Negative squares are clipped to 0.
    """
    u0, u1, u2, u3 = tau_f, tau[0], tau[1], tau[2]
    s = np.empty(4)
    for i in range(4):
        w2 = mixer_inverse[i, 0] * u0 + mixer_inverse[i, 1] * u1 + mixer_inverse[i, 2] * u2 + mixer_inverse[i, 3] * u3
        s[i] = math.sqrt(w2) if w2 > 0.0 else 0.0
    return s[3] + s[2] - s[1] - s[0]


@njit
def translational_derivative(x: np.ndarray, phi: float, theta: float, psi: float, tau_f: float, d: np.ndarray,
                             mass: float, g: float, Kp: np.ndarray, out: np.ndarray) -> None:
    """(1) rows 1-3 into ``out[0:6]``: p' = v, v' = thrust along the body z axis of the attitude (phi, theta, psi)
    (rad), gravity, drag K/m and the disturbance d_v. The plant passes its own attitude; the predictor
    (:mod:`.predict`) the commanded one."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3] = tau_f * (cphi * sth * cpsi + sphi * spsi) / mass - Kp[0] * x[3] / mass + d[0]
    out[4] = tau_f * (cphi * sth * spsi - sphi * cpsi) / mass - Kp[1] * x[4] / mass + d[1]
    out[5] = tau_f * (cphi * cth) / mass - g - Kp[2] * x[5] / mass + d[2]


@njit
def plant_derivative(x: np.ndarray, tau_f: float, tau: np.ndarray, d: np.ndarray, mass: float, g: float,
                     J: np.ndarray, Kp: np.ndarray, Ka: np.ndarray, Jr: float, omega_bar: float,
                     out: np.ndarray) -> None:
    """Right-hand side of eq. (1) (equivalently (3)) with already-saturated inputs; d = [d_v (3), d_omega (3)]."""
    dphi, dtheta, dpsi = x[9], x[10], x[11]
    translational_derivative(x, x[6], x[7], x[8], tau_f, d, mass, g, Kp, out)
    out[6] = dphi
    out[7] = dtheta
    out[8] = dpsi
    # rotational dynamics, (1) rows 4-6 (Euler-angle form, as in the paper)
    Jx, Jy, Jz = J[0], J[1], J[2]
    out[9] = dtheta * dpsi * (Jy - Jz) / Jx - Jr / Jx * dtheta * omega_bar - Ka[0] / Jx * dphi + tau[0] / Jx + d[3]
    out[10] = dphi * dpsi * (Jz - Jx) / Jy - Jr / Jy * dphi * omega_bar - Ka[1] / Jy * dtheta + tau[1] / Jy + d[4]
    out[11] = dphi * dtheta * (Jx - Jy) / Jz - Ka[2] / Jz * dpsi + tau[2] / Jz + d[5]


@njit
def _rk4_step(x: np.ndarray, tau_f: float, tau: np.ndarray, d0: np.ndarray, dm: np.ndarray, d1: np.ndarray,
              dt: float, mass: float, g: float, J: np.ndarray, Kp: np.ndarray, Ka: np.ndarray, Jr: float,
              omega_bar: float) -> np.ndarray:
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    plant_derivative(x, tau_f, tau, d0, mass, g, J, Kp, Ka, Jr, omega_bar, k1)
    plant_derivative(x + 0.5 * dt * k1, tau_f, tau, dm, mass, g, J, Kp, Ka, Jr, omega_bar, k2)
    plant_derivative(x + 0.5 * dt * k2, tau_f, tau, dm, mass, g, J, Kp, Ka, Jr, omega_bar, k3)
    plant_derivative(x + dt * k3, tau_f, tau, d1, mass, g, J, Kp, Ka, Jr, omega_bar, k4)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class QuadrotorPlant:
    """Eq. (1)-(4) integrated at a fixed step.

    ``step(thrust_N, torque_N_m)`` saturates the inputs by (4), advances one ``dt_s`` by RK4 and returns the new
    state vector. The time is kept as an integer step count so that t = k dt exactly (the disturbance jump at
    t = 30 s falls on a step boundary). ``ground=True`` adds a floor at z = 0 (for simbridge's vehicle on the
    ground); the paper scenario has none.
    """

    def __init__(self, params: PlantParams, x0: np.ndarray, dt_s: float = 0.001,
                 disturbance: Disturbance | None = None, ground: bool = False):
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (12,):
            raise ValueError(f"plant state must have 12 entries, got shape {x0.shape}")
        if not dt_s > 0:
            raise ValueError("dt_s must be > 0")
        self.params = params
        self.dt_s = float(dt_s)
        self.disturbance = disturbance if disturbance is not None else NoDisturbance()
        self.ground = ground
        self.x = x0.copy()
        self._x_made = None  # the state array step3 made last (anything else is checked before its kernel reads it)
        self.steps = 0
        self._applied = np.zeros(4)  # the inputs that acted over the last step: [tau_f (N), tau (3, N m)]
        self._d = np.zeros((3, 6))  # the disturbance at the last step's RK4 stage times t0, t0 + dt/2, t0 + dt
        self._given = np.zeros((3, 6))  # (a disturbance the kernel cannot compute: its three vectors, from Python)
        self._dist = np.zeros(4)  # (the paper's (65): start_s, jump_s, scale, jump_scale)
        self._dist_spec: tuple | None = None
        tau = params.motor_time_constant_s
        self._lag_keep = math.exp(-self.dt_s / tau) if tau > 0 else 0.0  # share of the old actuator state kept
        self._actuator = np.zeros(4)  # lagged [tau_f, tau (3)], once _lag_started (at the first input)
        self._lag_started = False
        self.rotor_command = np.zeros(4)  # the rotors' lagged commands u (rotor_layout "x" / "plus")
        self._rotor_started = False
        self._rotor_out = np.zeros(4)
        # the box (4): the whole step in one kernel (plant_kernel.py); the rotors take the general path
        self.fused = params.rotor_B is None
        from . import plant_kernel  # (here: it imports this module's kernels)

        self._dist_given = plant_kernel.DIST_GIVEN
        self._consts = plant_kernel.kernel_constants(params, self.dt_s, self._lag_keep)  # the kernel's numbers
        self._work = np.empty((6, 12))  # the kernel's scratch
        self._kernel = plant_kernel.fused_step
        if self.fused:
            # its compiled entry (offboard.jit.compiled_entry), typed on scratch copies of this plant's arrays: the
            # step passes only arrays the plant made itself (float64, C order), the new state too
            scratch = [a.copy() for a in (self.x, self._dist, self._given, self._actuator, self._consts,
                                          np.asarray(params.mixer_inverse, float), self._applied, self._d,
                                          self._work, self.x)]
            x, dist, given, actuator, consts, mixer_inverse, applied, d, work, out = scratch
            self._mixer_inverse = mixer_inverse.copy()
            self._kernel = compiled_entry(plant_kernel.fused_step, x, 0.0, 0.0, 0.0, 0.0, 0.0, plant_kernel.DIST_NONE,
                                          dist, given, actuator, False, bool(ground), consts, mixer_inverse, applied,
                                          d, work, out)

    @property
    def last_thrust_N(self) -> float:
        """tau_f (N) that acted over the last step (saturated, lagged)."""
        return float(self._applied[0])

    @property
    def last_torque_N_m(self) -> np.ndarray:
        """tau (3, N m) that acted over the last step (saturated, lagged)."""
        return self._applied[1:4].copy()

    @property
    def last_disturbance(self) -> np.ndarray:
        """The external disturbance at the start of the last step ([d_v (m/s^2), d_omega (rad/s^2)])."""
        return self._d[0].copy()

    @property
    def t_s(self) -> float:
        return self.steps * self.dt_s

    def saturate_inputs(self, thrust_N: float, torque_N_m: np.ndarray) -> tuple[float, np.ndarray]:
        """Eq. (4) on all four channels: the actuators' own limits (the controller applies its model of (4) in
        ``offboard.control.numerics.saturate``). Non-finite demands become 0 (never reach the integrator)."""
        p = self.params
        f = float(thrust_N) if math.isfinite(thrust_N) else 0.0
        f = min(max(f, 0.0 if p.rotor_B is not None else -p.thrust_max_N), p.thrust_max_N)
        tq = np.asarray(torque_N_m, dtype=float)
        tq = np.where(np.isfinite(tq), tq, 0.0)
        if p.rotor_B is not None:
            return f, tq  # the rotors limit the torques (rotors.py), not the box
        tq = np.clip(tq, -p.torque_max_N_m, p.torque_max_N_m)
        return f, tq

    def step(self, thrust_N: float, torque_N_m: np.ndarray) -> np.ndarray:
        """(4), the lag, RK4 over (1) and the ground: one ``dt_s``; returns the new state (a new array)."""
        if self.fused:
            return self.step3(thrust_N, torque_N_m[0], torque_N_m[1], torque_N_m[2])
        return self.step_general(thrust_N, torque_N_m)

    def step3(self, thrust_N: float, tau_phi: float, tau_theta: float, tau_psi: float) -> np.ndarray:
        """:meth:`step` with the torques (N m) as three floats, through the fused kernel (plant_kernel.py; the box
        (4) only: the rotors go through :meth:`step_general`)."""
        if not self.fused:
            return self.step_general(thrust_N, np.array([tau_phi, tau_theta, tau_psi], dtype=float))
        p = self.params
        t0, dt = self.steps * self.dt_s, self.dt_s
        dist = self.disturbance
        spec = dist.kernel_spec() if hasattr(dist, "kernel_spec") else None
        if spec is None:
            mode = self._dist_given
            g = self._given
            g[0] = dist(t0)
            g[1] = dist(t0 + 0.5 * dt)
            g[2] = dist(t0 + dt)
        else:
            mode = spec[0]
            if spec != self._dist_spec:
                self._dist_spec = spec
                self._dist[:] = spec[1:]
        x_now = self.x
        if x_now is not self._x_made:  # set from outside the step: the compiled entry reads float64, C order, 12
            x_now = self.x = _state_vector(x_now)
        x = _empty(12)  # a new array each step: callers may keep the last state
        self._x_made = x
        self._kernel(x_now, float(thrust_N), float(tau_phi), float(tau_theta), float(tau_psi), t0, mode,
                     self._dist, self._given, self._actuator, self._lag_started, self.ground, self._consts,
                     self._mixer_inverse, self._applied, self._d, self._work, x)
        self._lag_started = True
        self.x = x
        self.steps += 1
        return x

    def step_general(self, thrust_N: float, torque_N_m: np.ndarray) -> np.ndarray:
        """The step from its pieces: (4) (``saturate_inputs``), the rotors or the lag, the disturbance sampled in
        Python at the RK4 stage times, RK4 over (1), the ground. The rotor airframes' path, and the reference the
        fused kernel is checked against."""
        p = self.params
        f, tq = self.saturate_inputs(thrust_N, torque_N_m)
        if p.rotor_B is not None:
            f, tq = self._through_rotors(f, tq)
        elif self._lag_keep > 0.0:
            f, tq = self._lagged(f, tq)
        t0, dt = self.t_s, self.dt_s
        d0 = self.disturbance(t0)
        dm = self.disturbance(t0 + 0.5 * dt)
        d1 = self.disturbance(t0 + dt)
        omega_bar = rotor_speed_residual(f, tq, p.mixer_inverse)
        x = _rk4_step(self.x, f, tq, d0, dm, d1, dt, p.mass_kg, p.gravity_m_s2, p.inertia_kg_m2, p.drag_position,
                      p.drag_attitude, p.rotor_inertia_kg_m2, omega_bar)
        if self.ground and x[2] <= 0.0:
            x[2] = 0.0
            if x[5] < 0.0:
                x[5] = 0.0
            if f * math.cos(x[6]) * math.cos(x[7]) <= p.mass_kg * p.gravity_m_s2:
                # resting on the ground: no sliding, no tipping
                x[3] = x[4] = 0.0
                x[9] = x[10] = x[11] = 0.0
        self.x = x
        self.steps += 1
        self._applied[0] = f
        self._applied[1:4] = tq
        self._d[0], self._d[1], self._d[2] = d0, dm, d1
        return x

    def _lagged(self, f: float, tq: np.ndarray) -> tuple[float, np.ndarray]:
        """The actuators' first-order lag advanced one step (exact for the input held over it); its new value."""
        a = self._actuator
        if not self._lag_started:
            self._lag_started = True
            a[0] = f
            a[1:] = tq
        else:
            k = self._lag_keep
            a[0] = k * a[0] + (1.0 - k) * f
            a[1:] = k * a[1:] + (1.0 - k) * tq
        return float(a[0]), a[1:].copy()

    def _through_rotors(self, f: float, tq: np.ndarray) -> tuple[float, np.ndarray]:
        """The demand allocated to the rotors, saturated, lagged and through the thrust curve (rotors.py)."""
        p, out = self.params, self._rotor_out
        rotor_step(f, tq, p.rotor_B, p.rotor_B_inv, p.rotor_thrust_max_N, p.rotor_thrust_curve,
                   p.thrust_model_factor, self._lag_keep, self.rotor_command, self._rotor_started, out)
        self._rotor_started = True
        return float(out[0]), out[1:].copy()

    def lumped_disturbance(self, thrust_N: float, torque_N_m: np.ndarray, d: np.ndarray) -> np.ndarray:
        """D_p = f_v(v) + d_v and D_a = f_omega(omega) + d_omega of (44): what the SSNNs estimate.

        Computed as the true acceleration minus the nominal input part (sat(tau_f) Xi - g e_z, J^-1 sat(tau)).
        """
        p = self.params
        f, tq = self.saturate_inputs(thrust_N, torque_N_m)
        acc = self.acceleration(f, tq, d)
        phi, theta, psi = self.x[6], self.x[7], self.x[8]
        xi = np.array([math.cos(phi) * math.sin(theta) * math.cos(psi) + math.sin(phi) * math.sin(psi),
                       math.cos(phi) * math.sin(theta) * math.sin(psi) - math.sin(phi) * math.cos(psi),
                       math.cos(phi) * math.cos(theta)])
        out = np.empty(6)
        out[:3] = acc[3:6] - (f * xi / p.mass_kg - np.array([0.0, 0.0, p.gravity_m_s2]))
        out[3:] = acc[9:12] - tq / p.inertia_kg_m2
        return out

    def acceleration(self, thrust_N: float, torque_N_m: np.ndarray, d: np.ndarray | None = None) -> np.ndarray:
        """d x / d t at the current state for the given (saturated here) inputs: handy for tests and checks."""
        p = self.params
        f, tq = self.saturate_inputs(thrust_N, torque_N_m)
        out = np.empty(12)
        plant_derivative(self.x, f, tq, np.zeros(6) if d is None else np.asarray(d, float), p.mass_kg,
                         p.gravity_m_s2, p.inertia_kg_m2, p.drag_position, p.drag_attitude, p.rotor_inertia_kg_m2,
                         rotor_speed_residual(f, tq, p.mixer_inverse), out)
        return out
