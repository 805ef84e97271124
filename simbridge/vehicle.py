"""The built-in vehicle: the one plant (:mod:`offboard.model.plant`, eq. 1-4) with ground contact, the scenario's
disturbance ([disturbance], by default eq. 65) on a clock that starts when the scenario starts, and its state in
MAVLink frames.

The plant is the config's ``[plant]`` (what the vehicle is; it defaults key by key to ``[model]``, what the
controller believes). With ``[noise]`` on, the state views (``position_ned`` ... ``body_rates_frd``, so the
telemetry and the autopilot loops that read them) are the sensed state: the true state plus Gaussian noise, one
draw per plant step, from the configured seed. ``x`` and ground contact stay the truth.

No I/O here. ``SimVehicle.step(thrust_N, torque_N_m)`` advances one plant step (``dt_s``, 1 ms by default) and
returns the new paper-frame state vector.
"""

from __future__ import annotations

import math

import numpy as np

from offboard.config import Config
from offboard.model import frames
from offboard.model.noise import MeasurementNoise
from offboard.model.plant import PlantParams, QuadrotorPlant
from offboard.model.scenario import KERNEL_NONE, Disturbance, Push, disturbance_from_config, initial_state

__all__ = ["ScenarioClockDisturbance", "SimVehicle", "LANDED_ON_GROUND_Z_M", "LANDED_MAX_CLIMB_M_S"]

LANDED_ON_GROUND_Z_M = 1e-3  # a vehicle at most this high (m) ...
LANDED_MAX_CLIMB_M_S = 0.05  # ... climbing at most this fast (m/s) counts as on the ground


class ScenarioClockDisturbance:
    """A :class:`~offboard.model.scenario.Disturbance` on the scenario clock: zero until :meth:`start` (simbridge
    calls it when the vehicle first enters OFFBOARD / guided), then ``inner(t - start)``, so the flight meets the
    t = 30 s jump of (65) at the same scenario time as the offline simulation.

    ``inner`` and the start are fixed once set (read-only properties; ``inner``'s own parameters are not changed
    after it is given), so :meth:`kernel_spec`, which the plant reads at every step, is worked out once at
    construction and once at :meth:`start`, not per step."""

    def __init__(self, inner: Disturbance | None):
        self._inner = inner  # None: no disturbance at all
        self._started_at_s: float | None = None
        self._zero = np.zeros(6)
        self._kernel_spec = self._work_out_kernel_spec()

    @property
    def inner(self) -> Disturbance | None:
        return self._inner

    @property
    def started_at_s(self) -> float | None:
        """Plant time (s) at which the scenario clock started (None: not yet)."""
        return self._started_at_s

    @property
    def enabled(self) -> bool:
        return self._inner is not None

    def start(self, t_s: float) -> None:
        if self._started_at_s is None:
            self._started_at_s = float(t_s)
            self._kernel_spec = self._work_out_kernel_spec()

    def __call__(self, t_s: float) -> np.ndarray:
        if self._started_at_s is None or self._inner is None:
            return self._zero
        return self._inner(t_s - self._started_at_s)

    def kernel_spec(self) -> tuple | None:
        """The fused plant kernel's view (``offboard.model.plant_kernel``): zero before the start, (65) of
        t - start_s after it; None (sampled in Python) for an inner disturbance the kernel does not compute."""
        return self._kernel_spec

    def _work_out_kernel_spec(self) -> tuple | None:
        """:meth:`kernel_spec` from the start and the inner disturbance's own ``kernel_spec``."""
        if self._started_at_s is None or self._inner is None:
            return KERNEL_NONE
        spec = getattr(self._inner, "kernel_spec", None)
        if spec is None:
            return None
        spec = spec()
        if spec[0] == 0:
            return KERNEL_NONE
        if spec[1] != 0.0:
            return None
        return (spec[0], self._started_at_s) + spec[2:]


class SimVehicle:
    """Plant + disturbance + ground (+ sensor noise on the views). Time is the plant's step count (t = k dt).

    ``disturbance``: None or True = the config's [disturbance] (off when its kind is "none"), False = off
    (``--no-disturbance``). ``push``: (force_N (3, paper frame), start_s, duration_s) on the same scenario clock,
    or None (``--push``)."""

    def __init__(self, cfg: Config, disturbance: bool | None = None, x0: np.ndarray | None = None,
                 dt_s: float | None = None, push: tuple | None = None):
        self.cfg = cfg
        self.params = PlantParams.from_model(cfg.plant)
        enabled = cfg.disturbance.kind != "none" and disturbance is not False
        inner = disturbance_from_config(cfg) if enabled else None
        if push is not None:
            inner = Push(inner, push[0], push[1], push[2], cfg.plant.mass_kg)
        self.disturbance = ScenarioClockDisturbance(inner)
        self.noise = MeasurementNoise(cfg.noise, cfg.scenario.dt_s if dt_s is None else dt_s) if cfg.noise.enabled \
            else None
        self._sensed_step = -1
        self._sensed = None
        x0 = initial_state(cfg.scenario) if x0 is None else np.asarray(x0, float)
        self.plant = QuadrotorPlant(self.params, x0, cfg.scenario.dt_s if dt_s is None else dt_s,
                                    self.disturbance, ground=True)
        self.x0 = x0.copy()
        self._q_cache_step = self._e_cache_step = self._w_cache_step = self._m_cache_step = -1
        self._q_cache = self._e_cache = self._w_cache = self._m_cache = None

    # ---------------------------------------------------------------------------------------------- time, stepping
    @property
    def dt_s(self) -> float:
        return self.plant.dt_s

    @property
    def t_s(self) -> float:
        return self.plant.t_s

    @property
    def steps(self) -> int:
        return self.plant.steps

    @property
    def time_boot_ms(self) -> int:
        return int(round(self.plant.steps * self.plant.dt_s * 1000.0)) & 0xFFFFFFFF

    @property
    def time_boot_us(self) -> int:
        return int(round(self.plant.steps * self.plant.dt_s * 1e6))

    @property
    def x(self) -> np.ndarray:
        return self.plant.x

    @property
    def scenario_time_s(self) -> float | None:
        """Time on the scenario clock (None before the scenario started)."""
        s = self.disturbance.started_at_s
        return None if s is None else self.t_s - s

    def start_scenario(self) -> None:
        self.disturbance.start(self.t_s)

    def step(self, thrust_N: float, torque_N_m: np.ndarray) -> np.ndarray:
        x = self.plant.step(thrust_N, torque_N_m)
        if self.noise is not None:
            self.noise.observe(x)
        return x

    # ------------------------------------------------------------------------------------------------- state views
    def on_ground(self) -> bool:
        x = self.plant.x
        return x[2] <= LANDED_ON_GROUND_Z_M and x[5] <= LANDED_MAX_CLIMB_M_S

    def sensed(self) -> np.ndarray:
        """The state the sensors report ([noise]): the plant's x, or x plus one noise draw per plant step."""
        if self.noise is None:
            return self.plant.x
        if self._sensed_step != self.plant.steps:
            self._sensed = self.noise.measure(self.plant.x, self.plant.t_s)
            self._sensed_step = self.plant.steps
        return self._sensed

    def position_ned(self) -> np.ndarray:
        return frames.enu_to_ned(self.sensed()[0:3])

    def velocity_ned(self) -> np.ndarray:
        return frames.enu_to_ned(self.sensed()[3:6])

    def euler_ned(self) -> np.ndarray:
        """MAVLink ATTITUDE (roll, pitch, yaw), rad, yaw wrapped to [-pi, pi] (computed once per plant step)."""
        if self._e_cache_step != self.plant.steps:
            self._e_cache = frames.paper_euler_to_ned_euler(self.sensed()[6:9])
            self._e_cache_step = self.plant.steps
        return self._e_cache

    def quaternion_ned(self) -> np.ndarray:
        """[w, x, y, z], NED <- body FRD (computed once per plant step)."""
        return np.array(self.quaternion_ned_wxyz())

    def quaternion_ned_wxyz(self) -> tuple[float, float, float, float]:
        """:meth:`quaternion_ned` as a tuple of floats (computed once per plant step; the inner loop's form)."""
        if self._q_cache_step != self.plant.steps:
            e = self.sensed()
            self._q_cache = frames.paper_euler_to_ned_wxyz(float(e[6]), float(e[7]), float(e[8]))
            self._q_cache_step = self.plant.steps
        return self._q_cache

    def body_rates_frd(self) -> np.ndarray:
        """MAVLink ATTITUDE body rates (FRD), rad/s (computed once per plant step)."""
        if self._w_cache_step != self.plant.steps:
            x = self.sensed()
            self._w_cache = frames.paper_rates_to_frd_body_rates(x[6:9], x[9:12])
            self._w_cache_step = self.plant.steps
        return self._w_cache

    def mavlink_state(self) -> tuple:
        """(roll, pitch, yaw, rollspeed, pitchspeed, yawspeed, x, y, z, vx, vy, vz): ATTITUDE's and
        LOCAL_POSITION_NED's values, the same as :meth:`euler_ned`, :meth:`body_rates_frd`, :meth:`position_ned` and
        :meth:`velocity_ned` give, as floats (computed once per plant step: the lockstep frame)."""
        if self._m_cache_step != self.plant.steps:
            self._m_cache = frames.paper_state_to_mavlink(self.sensed())
            self._m_cache_step = self.plant.steps
        return self._m_cache

    def yaw_ned(self) -> float:
        """NED yaw (rad) of the current attitude."""
        return float(self.euler_ned()[2])

    def tilt_rad(self) -> float:
        x = self.plant.x
        c = math.cos(x[6]) * math.cos(x[7])
        return math.acos(max(-1.0, min(1.0, c)))
