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
from ..jit import compiled_entry
from . import plant_kernel
from .dynamics import (TORQUE_INPUTS, U_F, U_OMEGA_BAR, U_TAU, W_INPUT, plant_constants, plant_derivative, rk4_step,
                       rotor_speed_residual)
from .rotors import effectiveness, rotor_constants, rotor_step
from .scenario import Disturbance, NoDisturbance

_empty = np.empty  # (a global: the fused step allocates the new state every step)


def _state_vector(x) -> np.ndarray:
    """``x`` as the plant's state array: 12 float64 in C order (a copy if it is not one already)."""
    a = np.ascontiguousarray(x, dtype=float)
    if a.shape != (12,):
        raise ValueError(f"plant state must have 12 entries, got shape {a.shape}")
    return a

__all__ = ["PlantParams", "QuadrotorPlant", "plant_derivative", "rotor_speed_residual"]  # (the last two re-exported from .dynamics)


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
        tau = params.motor_time_constant_s
        self._lag_keep = math.exp(-self.dt_s / tau) if tau > 0 else 0.0  # share of the old actuator state kept
        # the fused kernel's arrays, as views of its one step buffer (plant_kernel.S_*)
        self.step_buffer = b = plant_kernel.step_buffer(plant_constants(params, self.dt_s, self._lag_keep),
                                                        params.mixer_inverse, ground)
        self._applied = b[plant_kernel.S_APPLIED]  # the inputs that acted over the last step: [tau_f (N), tau (3, N m)]
        self._d = b[plant_kernel.S_D].reshape(3, 6)  # the disturbance at the last step's RK4 stage times t0, +dt/2, +dt
        self._given = b[plant_kernel.S_GIVEN].reshape(3, 6)  # (a disturbance the kernel cannot compute, from Python)
        self._dist = b[plant_kernel.S_DIST]  # (the paper's (65): start_s, jump_s, scale, jump_scale)
        self._dist_spec: tuple | None = None
        self._dist_mode = plant_kernel.DIST_NONE
        self._actuator = b[plant_kernel.S_ACTUATOR]  # lagged [tau_f, tau (3)], once _lag_started (at the first input)
        self._lag_started = False
        self._consts = b[plant_kernel.S_CONSTS]  # the kernels' numbers (.dynamics)
        self._work = b[plant_kernel.S_WORK].reshape(6, 12)  # the kernels' scratch (.dynamics.rk4_step's rows)
        self.rotor_command = np.zeros(4)  # the rotors' lagged commands u (rotor_layout "x" / "plus")
        self._rotor_started = False
        self._rotor_out = np.zeros(4)
        self._rotor = rotor_constants(params, self._lag_keep) if params.rotor_B is not None else None
        # the box (4): the whole step in one kernel (plant_kernel.py); the rotors take the general path
        self.fused = params.rotor_B is None
        self._dist_given = plant_kernel.DIST_GIVEN
        self._stages = np.empty((3, 6))  # the general step's disturbance at the RK4 stage times
        self._kernel = plant_kernel.fused_step
        if self.fused:
            # its compiled entry (offboard.jit.compiled_entry), typed on scratch copies of this plant's arrays: the
            # step passes only arrays the plant made itself (float64, C order), the new state too
            self._kernel = compiled_entry(plant_kernel.fused_step, self.x.copy(), 0.0, 0.0, 0.0, 0.0, 0.0, b.copy(),
                                          self.x.copy())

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
        if mode != self._dist_mode or (spec is not None and spec != self._dist_spec):
            self.set_kernel_disturbance(mode, spec)
        x_now = self.x
        if x_now is not self._x_made:  # set from outside the step: the compiled entry reads float64, C order, 12
            x_now = self.x = _state_vector(x_now)
        x = _empty(12)  # a new array each step: callers may keep the last state
        self._x_made = x
        self._kernel(x_now, float(thrust_N), float(tau_phi), float(tau_theta), float(tau_psi), t0, self.step_buffer, x)
        if not self._lag_started:
            self._lag_started = True
            self.step_buffer[plant_kernel.S_LAG_STARTED] = 1.0
        self.x = x
        self.steps += 1
        return x

    def set_kernel_disturbance(self, mode: int, spec: tuple | None) -> None:
        """The fused kernel's disturbance in the step buffer: its mode flag (plant_kernel.DIST_*), and (65)'s numbers
        from ``spec`` (``kernel_spec()``: mode, start_s, jump_s, scale, jump_scale) where one is given. Called where
        either changed: by :meth:`step3`, and by whatever else steps the buffer (plant_fold.held_steps)."""
        if spec is not None and spec != self._dist_spec:
            self._dist_spec = spec
            self._dist[:] = spec[1:]
        if mode != self._dist_mode:
            self._dist_mode = mode
            self.step_buffer[plant_kernel.S_DIST_MODE] = mode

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
        u = self._work[W_INPUT]
        u[U_F], u[U_TAU], u[U_OMEGA_BAR] = f, tq, rotor_speed_residual(f, tq, p.mixer_inverse)
        stages = self._stages
        stages[0], stages[1], stages[2] = d0, dm, d1
        x = np.empty(12)
        rk4_step(TORQUE_INPUTS, _state_vector(self.x), stages, dt, self._consts, self._work, x)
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
            self.step_buffer[plant_kernel.S_LAG_STARTED] = 1.0  # (the fused kernel's copy of the flag)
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
        rotor_step(f, tq, self._rotor, self.rotor_command, self._rotor_started, out)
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
        plant_derivative(self.x, f, tq, np.zeros(6) if d is None else np.asarray(d, float), self._consts,
                         rotor_speed_residual(f, tq, p.mixer_inverse), out)
        return out
