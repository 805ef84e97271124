"""The controller contract: what goes in (state, reference) and what comes out (thrust, torques, internals).

Everything is in the paper frame (docs/design.md §4): world x, y horizontal, z up; Euler angles ZYX (phi, theta, psi);
the attitude model uses Euler rates (d Theta / dt = omega). Conversion to MAVLink frames is ``offboard.model.frames``.

A controller is any object with

    name: str
    reset() -> None
    update(t_s: float, state: VehicleState, ref: Reference) -> ControlOutput
    internals() -> Internals

and optionally ``reopen_envelope(axis, t_s, rho_m)`` (:class:`EnvelopeRecovery`, for the supervisor).

``update`` may return the same :class:`ControlOutput` object every call, filled in place (it is on the hot path);
copy what you keep. ``out.internals`` may hold some values from an earlier step (a controller may update the
expensive ones only on request); ``internals()`` brings every field up to date and returns it: call it when you
sample (the run log, telemetry), not on every step.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


# The names and order of every per-axis and per-channel array of this contract (Internals, the run log, telemetry)
POSITION_AXES = ("x", "y", "z")
ATTITUDE_AXES = ("phi", "theta", "psi")
AXES = POSITION_AXES + ATTITUDE_AXES  # rho, eps, violations, filter_error, eta_hat, d_hat, mu_hat
CHANNELS = ("f", "phi", "theta", "psi")  # saturation channels: delta_u, saturated (thrust, then the three torques)
CHANNEL_NAMES = ("thrust", "phi", "theta", "psi")  # the same channels as summary.json and telemetry spell them
AXIS_CHANNEL = (0, 0, 0, 1, 2, 3)  # axis -> the channel whose saturation widens its envelope (18): x, y, z <- f


def _zeros(n: int):
    return field(default_factory=lambda: np.zeros(n))


@dataclass
class VehicleState:
    """The vehicle's state in the paper frame."""

    position_m: np.ndarray = _zeros(3)  # p = [x, y, z], z up
    velocity_m_s: np.ndarray = _zeros(3)  # v
    euler_rad: np.ndarray = _zeros(3)  # Theta = [phi, theta, psi]
    euler_rate_rad_s: np.ndarray = _zeros(3)  # omega = d Theta / dt (Euler rates, as in the paper's model)

    @classmethod
    def from_vector(cls, x: np.ndarray) -> "VehicleState":
        """From the plant's 12-vector [p, v, Theta, omega]."""
        return cls(x[0:3].copy(), x[3:6].copy(), x[6:9].copy(), x[9:12].copy())

    def set_from_vector(self, x: np.ndarray) -> "VehicleState":
        """Overwrite in place from the plant's 12-vector (no allocation: the loops call this every step)."""
        self.position_m[:] = x[0:3]
        self.velocity_m_s[:] = x[3:6]
        self.euler_rad[:] = x[6:9]
        self.euler_rate_rad_s[:] = x[9:12]
        return self

    def to_vector(self) -> np.ndarray:
        return np.concatenate([self.position_m, self.velocity_m_s, self.euler_rad, self.euler_rate_rad_s])


@dataclass
class Reference:
    """What to track: position and its first two derivatives, and the desired yaw."""

    position_m: np.ndarray = _zeros(3)  # p_d
    velocity_m_s: np.ndarray = _zeros(3)  # dp_d/dt
    acceleration_m_s2: np.ndarray = _zeros(3)  # d2p_d/dt2 (the feed-forward of ft-do and px4-pos)
    yaw_rad: float = 0.0  # psi_d
    yaw_rate_rad_s: float = 0.0


@dataclass
class Internals:
    """Every internal that telemetry and the run log show. NaN where a controller has no such quantity."""

    position_error_m: np.ndarray = _zeros(3)  # e_p1 = p - p_d (17)
    velocity_error_m_s: np.ndarray = _zeros(3)  # e_p2 = v - hat z_p (17)
    attitude_error_rad: np.ndarray = _zeros(3)  # e_a1 = Theta - hat Theta_d (40)
    rate_error_rad_s: np.ndarray = _zeros(3)  # e_a2 = omega - hat z_a
    rho: np.ndarray = _zeros(6)  # envelope (18), [x, y, z, phi, theta, psi]
    eps: np.ndarray = _zeros(6)  # transformed error (24)
    delta_u: np.ndarray = _zeros(4)  # saturation auxiliary (19), [f, phi, theta, psi]
    filter_error: np.ndarray = _zeros(6)  # xi = z - hat z (29), [z_p, z_a]
    eta_hat: np.ndarray = _zeros(6)  # adaptive bound (27), [z_p, z_a]
    virtual_velocity_m_s: np.ndarray = _zeros(3)  # z_p (26), before the filter
    desired_euler_filtered_rad: np.ndarray = _zeros(3)  # hat Theta_d
    neurons: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int64))  # [position, attitude]
    splits: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int64))
    prunes: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int64))
    weight_norm: np.ndarray = _zeros(2)  # ||hat W_p||_F, ||hat W_a||_F
    d_hat: np.ndarray = _zeros(6)  # hat D_p, hat D_a = hat W^T h (45)
    mu_hat: np.ndarray = _zeros(6)  # robust-term estimates (49)
    violations: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=np.int64))  # steps with |e| >= rho
    # envelope recoveries per axis since the last reset (OURS: the supervisor's reopen, envelope.py); 0 for a
    # controller without them (ft-do's envelope is a monitor only)
    recoveries: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=np.int64))
    # steps whose envelope the controller itself widened (OURS, envelope.py "Containment"): ``contained`` by the
    # containment, ``floored`` by the position floor held under torque saturation; 0 for a controller without them
    contained: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=np.int64))
    floored: np.ndarray = field(default_factory=lambda: np.zeros(6, dtype=np.int64))
    # steps outside (18) as printed, never widened, per axis, where the controller widens its own envelope; None:
    # it does not, and ``violations`` are those
    violations_unwidened: np.ndarray | None = None
    nonfinite_events: int = 0  # steps where a non-finite value was caught and replaced


@dataclass
class ControlOutput:
    """One controller step. ``thrust_N`` / ``torque_N_m`` are saturated by (4): what the vehicle should apply."""

    thrust_N: float = 0.0
    torque_N_m: np.ndarray = _zeros(3)
    thrust_demand_N: float = 0.0  # tau_f before (4)
    torque_demand_N_m: np.ndarray = _zeros(3)  # tau_omega before (4)
    saturated: np.ndarray = field(default_factory=lambda: np.zeros(4, dtype=bool))  # [f, phi, theta, psi]
    desired_euler_rad: np.ndarray = _zeros(3)  # Theta_d from (38), unfiltered
    euler_rate_command_rad_s: np.ndarray = _zeros(3)  # hat z_a: the filtered attitude-loop virtual control
    # d hat Theta_d / dt of the command filter on Theta_d (27): the rate of the desired attitude along the path, the
    # attitude output's feed-forward ([setpoint] feedforward); zeros from a controller that has none
    desired_euler_rate_rad_s: np.ndarray = _zeros(3)
    internals: Internals = field(default_factory=Internals)


class Controller(Protocol):
    name: str

    def reset(self) -> None: ...

    def update(self, t_s: float, state: VehicleState, ref: Reference) -> ControlOutput: ...

    def internals(self) -> Internals: ...


class EnvelopeRecovery(Protocol):
    """What a controller whose law runs through the APPF envelope offers the supervisor (OURS, envelope.py):
    restart (18)'s decay of ``axis`` (0..5, ``AXES``) at ``t_s`` from a rho of at least ``rho_m``. Returns the new
    start value R_i. SSNN-APPC and its ablations have it; ft-do does not (its envelope is a monitor)."""

    def reopen_envelope(self, axis: int, t_s: float, rho_m: float) -> float: ...
