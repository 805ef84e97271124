"""What the vehicle flies and what pushes it: the ``ReferenceSource`` and ``Disturbance`` interfaces, with the
paper's simulation scenario (Section IV) as one implementation of each: reference (64), mutational disturbance (65),
initial state.

* A :class:`ReferenceSource` maps time to what to track: ``sample(t_s, out)`` fills position, velocity,
  acceleration (paper frame, m, m/s, m/s^2), yaw and yaw rate (rad, rad/s) into ``out`` and returns it. ``out`` is
  any object with those attributes (the controller's ``Reference``; the model layer does not import the controller).
* A :class:`Disturbance` maps time to the plant's external disturbance ``[d_v (3, m/s^2), d_omega (3, rad/s^2)]``.
  It is a pure function of t (the plant samples it at the RK4 stage times, several times per step).

Disturbances ([disturbance] ``kind``, each multiplied by ``scale``): ``paper`` = (65) with its jump at ``jump_s``
(:class:`PaperDisturbance`), ``none`` (:class:`NoDisturbance`), ``gust`` = steady wind plus seeded 1-cosine gusts
(:class:`GustDisturbance`, OURS). ``channel_scale`` (six factors, [x, y, z, phi, theta, psi]) multiplies each
channel on top (:class:`ChannelScaled`); all ones, the default, leaves the disturbance untouched.

The offline loop, the service and simbridge take these interfaces; :func:`reference_from_config` and
:func:`disturbance_from_config` build the configured ones.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from ..config import Config, DisturbanceConfig, ScenarioParams

__all__ = ["ReferenceSource", "ReferenceBuffer", "Disturbance", "PaperReference", "PaperDisturbance",
           "NoDisturbance", "GustDisturbance", "ChannelScaled", "reference", "disturbance", "initial_state",
           "reference_from_config", "disturbance_from_config"]


class ReferenceBuffer(Protocol):
    """Where a :class:`ReferenceSource` writes (``offboard.control.types.Reference`` is one)."""

    position_m: np.ndarray
    velocity_m_s: np.ndarray
    acceleration_m_s2: np.ndarray
    yaw_rad: float
    yaw_rate_rad_s: float


class ReferenceSource(Protocol):
    """t (s, since the reference started) -> position, velocity, acceleration and yaw to track."""

    def sample(self, t_s: float, out: ReferenceBuffer) -> ReferenceBuffer: ...


class Disturbance(Protocol):
    """t (s, on the scenario clock) -> [d_v (3, m/s^2), d_omega (3, rad/s^2)] acting on the plant (1)."""

    def __call__(self, t_s: float) -> np.ndarray: ...


# ---------------------------------------------------------------------------------------------------- eq. (64)

def reference(t_s: float, yaw_rad: float, out: ReferenceBuffer) -> ReferenceBuffer:
    """Eq. (64): x_d = 8 cos(0.3 t), y_d = 4 sin(0.6 t), z_d = 0.5 t, with analytic first and second derivatives."""
    c3, s3 = math.cos(0.3 * t_s), math.sin(0.3 * t_s)
    c6, s6 = math.cos(0.6 * t_s), math.sin(0.6 * t_s)
    # element by element: a tuple into a slice makes NumPy discover the tuple's type and shape, about 1 us each
    # (the paper mission samples this every step)
    p, v, a = out.position_m, out.velocity_m_s, out.acceleration_m_s2
    p[0], p[1], p[2] = 8.0 * c3, 4.0 * s6, 0.5 * t_s
    v[0], v[1], v[2] = -2.4 * s3, 2.4 * c6, 0.5
    a[0], a[1], a[2] = -0.72 * c3, -1.44 * s6, 0.0
    out.yaw_rad = yaw_rad
    out.yaw_rate_rad_s = 0.0
    return out


class PaperReference:
    """Eq. (64) as a :class:`ReferenceSource`, at a constant desired yaw (Section IV: psi_d = 0)."""

    name = "paper"  # summary.json "mission"

    def __init__(self, yaw_rad: float = 0.0):
        self.yaw_rad = float(yaw_rad)

    def sample(self, t_s: float, out: ReferenceBuffer) -> ReferenceBuffer:
        return reference(t_s, self.yaw_rad, out)


# ---------------------------------------------------------------------------------------------------- eq. (65)

# a disturbance's ``kernel_spec()`` (optional): how the plant's fused kernel computes it without calling Python
# (plant_kernel.DIST_*): (mode, start_s, jump_s, scale, jump_scale); a disturbance without one is sampled in Python
KERNEL_NONE = (0, 0.0, 0.0, 1.0, 1.0)

def disturbance(t_s: float, jump_s: float = 30.0) -> np.ndarray:
    """Eq. (65): [d_x, d_y, d_z] (m/s^2) and [d_phi, d_theta, d_psi] (rad/s^2), mutating at t = jump_s.

    Each sine and cosine is computed once (the plant calls this three times per RK4 step); the products are the
    same operations in the same order as the equation's, so the values are the same to the last bit."""
    t = t_s
    if t < jump_s:
        s2, c2 = math.sin(0.2 * t), math.cos(0.2 * t)
        return np.array([
            1.2 * s2 * c2,
            1.6 * math.cos(0.1 * t) * math.sin(0.3 * t),
            1.3 * math.sin(0.4 * t) * c2,
            0.3 * s2 * c2,
            0.2 * c2 * math.sin(0.1 * t),
            0.5 * s2 * math.cos(0.3 * t),
        ])
    s4, c4 = math.sin(0.4 * t), math.cos(0.4 * t)
    c2 = math.cos(0.2 * t)
    return np.array([
        6.0 * s4 * c4,
        6.0 * c2 * s4,
        6.0 * s4 * c4,
        2.0 * s4 * c4,
        2.0 * c2 * s4,
        2.0 * s4 * math.cos(0.3 * t),
    ])


class PaperDisturbance:
    """Eq. (65) as a :class:`Disturbance`, with an on/off switch, the jump time, a scale on the whole d and an extra
    factor on its part after the jump (a forced loss mid-flight: ``jump_scale`` 5 makes the jump 5 times harder)."""

    def __init__(self, enabled: bool = True, jump_s: float = 30.0, scale: float = 1.0, jump_scale: float = 1.0):
        self.enabled = enabled
        self.jump_s = jump_s
        self.scale = float(scale)
        self.jump_scale = float(jump_scale)

    def __call__(self, t_s: float) -> np.ndarray:
        if not self.enabled:
            return np.zeros(6)
        d = disturbance(t_s, self.jump_s)
        k = self.scale * (self.jump_scale if t_s >= self.jump_s else 1.0)
        if k != 1.0:  # 1 leaves (65) bit for bit
            d *= k
        return d

    def kernel_spec(self) -> tuple:
        """What the plant's fused kernel needs to compute this disturbance itself (plant_kernel.py): (mode,
        start_s, jump_s, scale, jump_scale); the same operations, so the same bits."""
        if not self.enabled:
            return KERNEL_NONE
        return (1, 0.0, float(self.jump_s), self.scale, self.jump_scale)


class NoDisturbance:
    """No external disturbance."""

    def __call__(self, t_s: float) -> np.ndarray:
        return np.zeros(6)

    def kernel_spec(self) -> tuple:
        return KERNEL_NONE


class GustDisturbance:
    """OURS (the paper has one disturbance, (65)): a steady wind plus a train of discrete gusts, seeded.

    d_v(t) = wind + g(t) a_k,  d_omega(t) = g(t) b_k,  g(t) = (1 - cos(2 pi (t - t_k) / T_g)) / 2 on [t_k, t_k + T_g)
    (the 1-cosine discrete gust shape of MIL-F-8785C), else 0; the whole d times ``scale``. Gust k starts at
    t_k = k P + U_k (P - T_g) in its own period [k P, (k + 1) P), so gusts never overlap; a_k is a random direction
    times ``peak_m_s2``, b_k random signs times ``peak_rad_s2``. U_k, a_k, b_k are drawn from a generator seeded
    by (seed, k): d(t) is a pure function of t and the seed, whatever order it is sampled in. Before t = 0: the
    wind only.
    """

    def __init__(self, wind_m_s2, peak_m_s2: float, peak_rad_s2: float, period_s: float, duration_s: float,
                 seed: int = 0, scale: float = 1.0):
        if not 0 < duration_s <= period_s:
            raise ValueError("a gust needs 0 < duration_s <= period_s")
        self.wind = np.asarray(wind_m_s2, dtype=float).reshape(3)
        self.peak_m_s2, self.peak_rad_s2 = float(peak_m_s2), float(peak_rad_s2)
        self.period_s, self.duration_s = float(period_s), float(duration_s)
        self.seed, self.scale = int(seed), float(scale)
        self._k, self._gust = None, None  # the last gust drawn (sampling is mostly in time order)

    @classmethod
    def from_config(cls, d: DisturbanceConfig) -> "GustDisturbance":
        return cls(d.wind_m_s2, d.gust_peak_m_s2, d.gust_peak_rad_s2, d.gust_period_s, d.gust_duration_s, d.seed,
                   d.scale)

    def gust(self, k: int) -> tuple[float, np.ndarray]:
        """Gust k: its start time t_k (s) and its peak [a_k (m/s^2), b_k (rad/s^2)]."""
        if self._k != k:
            rng = np.random.default_rng([self.seed, k])
            start = k * self.period_s + rng.uniform() * (self.period_s - self.duration_s)
            direction = rng.standard_normal(3)
            direction /= max(float(np.linalg.norm(direction)), 1e-12)
            signs = np.where(rng.uniform(size=3) < 0.5, -1.0, 1.0)
            self._k, self._gust = k, (start, np.concatenate([direction * self.peak_m_s2, signs * self.peak_rad_s2]))
        return self._gust

    def __call__(self, t_s: float) -> np.ndarray:
        d = np.zeros(6)
        d[:3] = self.wind
        if t_s >= 0.0:
            start, peak = self.gust(int(math.floor(t_s / self.period_s)))
            if start <= t_s < start + self.duration_s:
                d += 0.5 * (1.0 - math.cos(2.0 * math.pi * (t_s - start) / self.duration_s)) * peak
        return d * self.scale


class Push:
    """Another :class:`Disturbance` (or none) plus a push (OURS, issue 20; simbridge ``--push``): a constant force
    ``force_N`` (paper frame, ENU, z up) on the vehicle's centre of mass from ``start_s`` for ``duration_s`` of the
    disturbance's clock, as the acceleration force / ``mass_kg`` on the translational channels of (1)."""

    def __init__(self, inner: Disturbance | None, force_N, start_s: float, duration_s: float, mass_kg: float):
        force = np.asarray(force_N, dtype=float).reshape(3)
        if not (np.all(np.isfinite(force)) and math.isfinite(start_s) and math.isfinite(duration_s)
                and duration_s > 0 and mass_kg > 0):
            raise ValueError("a push needs a finite force, start and duration > 0, and a mass > 0")
        self.inner = inner
        self.accel = force / float(mass_kg)
        self.start_s, self.end_s = float(start_s), float(start_s) + float(duration_s)

    def __call__(self, t_s: float) -> np.ndarray:
        d = np.zeros(6) if self.inner is None else np.array(self.inner(t_s), dtype=float)
        if self.start_s <= t_s < self.end_s:
            d[:3] += self.accel
        return d


class ChannelScaled:
    """Another :class:`Disturbance` with each of its six channels multiplied by its own factor ([disturbance]
    ``channel_scale``): how an airframe file fits (65) to a frame whose authority differs per channel
    (docs/airframes.md section 6: the disturbance keeps the share of each channel's authority it takes on the paper's
    frame)."""

    def __init__(self, inner: Disturbance, factors):
        self.inner = inner
        self.factors = np.asarray(factors, dtype=float).reshape(6).copy()

    def __call__(self, t_s: float) -> np.ndarray:
        return self.inner(t_s) * self.factors


# ------------------------------------------------------------------------------------------------- Section IV

def initial_state(sc: ScenarioParams) -> np.ndarray:
    """Section IV: p(0) = [7, 1, 0] m, Theta(0) = [0, 0, -pi/4], at rest."""
    x = np.zeros(12)
    x[0:3] = sc.initial_position_m
    x[6:9] = sc.initial_euler_rad
    return x


def reference_from_config(cfg: Config) -> ReferenceSource:
    """The configured reference: today the paper's (64) at ``[scenario] desired_yaw_rad``."""
    return PaperReference(cfg.scenario.desired_yaw_rad)


class StepAdded:
    """OURS (issue 21): another :class:`Disturbance` plus a force step, ``accel_m_s2`` on d_v over
    [start_s, start_s + duration_s) (a wind step: [disturbance] step_force_N over the plant's mass)."""

    def __init__(self, inner: Disturbance, accel_m_s2, start_s: float, duration_s: float):
        self.inner = inner
        self.add = np.zeros(6)
        self.add[:3] = np.asarray(accel_m_s2, dtype=float).reshape(3)
        self.start_s, self.end_s = float(start_s), float(start_s) + float(duration_s)

    def __call__(self, t_s: float) -> np.ndarray:
        d = self.inner(t_s)
        return d + self.add if self.start_s <= t_s < self.end_s else d


class Burst:
    """OURS: another :class:`Disturbance` times ``factor`` over [start_s, start_s + duration_s) ([disturbance]
    burst_*): a short, hard push mid-flight (x5 for 1 s) after which the flight's own disturbance goes on."""

    def __init__(self, inner: Disturbance, factor: float, start_s: float, duration_s: float):
        self.inner = inner
        self.factor = float(factor)
        self.start_s, self.end_s = float(start_s), float(start_s) + float(duration_s)

    def __call__(self, t_s: float) -> np.ndarray:
        d = self.inner(t_s)
        return d * self.factor if self.start_s <= t_s < self.end_s else d


def disturbance_from_config(cfg: Config) -> Disturbance:
    """The configured disturbance ([disturbance] kind, scale, jump_s, the gust keys, then channel_scale, then the
    burst, then the force step)."""
    d = cfg.disturbance
    if d.kind == "paper":
        dist = PaperDisturbance(True, d.jump_s, d.scale, d.jump_scale)
    elif d.kind == "gust":
        dist = GustDisturbance.from_config(d)
    else:
        dist = NoDisturbance()
    if d.kind in ("paper", "gust") and not np.all(d.channel_scale == 1.0):  # all ones: the disturbance bit for bit
        dist = ChannelScaled(dist, d.channel_scale)
    if d.kind in ("paper", "gust") and d.burst_scale != 1.0 and d.burst_duration_s > 0:
        dist = Burst(dist, d.burst_scale, d.burst_start_s, d.burst_duration_s)
    if np.any(np.asarray(d.step_force_N) != 0.0) and d.step_duration_s > 0:
        dist = StepAdded(dist, np.asarray(d.step_force_N, dtype=float) / cfg.plant.mass_kg, d.step_start_s,
                         d.step_duration_s)
    return dist
