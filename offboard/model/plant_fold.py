"""Several plant steps under one held input in one compiled call: the lockstep exchange's steps (issue 19).

A lockstep setpoint under actuator control holds the same thrust and torques over every plant step it buys (four at
a 250 Hz state rate). :func:`held_steps` runs those steps in one call of :func:`held_steps_kernel`, which calls the
plant's own fused step (:func:`.plant_kernel.fused_step`: (4), the lag, (65) at the RK4 stage times, RK4 over (1),
the ground) once per step, with the arguments :meth:`.plant.QuadrotorPlant.step3` gives it, and records each new
state in the estimate model's delay line as :meth:`.noise.MeasurementNoise.observe` does. So the steps give the same
bits as that many ``step3`` + ``observe`` calls (``tests/test_plant_fold.py`` checks it, state for state).

It stops before a step that starts on the ground (``on_ground``'s test of ``simbridge.vehicle``: z at most
``ground_z_m``, climbing at most ``ground_climb_m_s``), where the autopilot's own per-step checks have work to do:
the caller flies that step its general way.
"""

from __future__ import annotations

import numpy as np

from ..jit import compiled_entry, njit
from . import plant_kernel

__all__ = ["HeldSteps", "held_steps", "warm_up", "held_steps_kernel", "HELD_F", "HELD_TAU", "HELD_DT", "HELD_GROUND_Z", "HELD_GROUND_VZ"]

# held_steps_kernel's float inputs ``held``: thrust (N), torques (3, N m), the step (s), the on-ground test's limits
HELD_F, HELD_TAU, HELD_DT, HELD_GROUND_Z, HELD_GROUND_VZ = 0, 1, 4, 5, 6
# its integer state ``ints``: plant steps so far, the delay line's head and fill, its delay (steps; 0: no line)
I_STEPS, I_HEAD, I_FILLED, I_DELAY = range(4)


@njit
def held_steps_kernel(x0: np.ndarray, plant_buffer: np.ndarray, held: np.ndarray, ints: np.ndarray,
                      history: np.ndarray, xs: np.ndarray, max_steps: int) -> int:
    """Up to ``max_steps`` plant steps from ``x0`` under the input ``held`` (see HELD_*); the state after step j in
    ``xs[j % 2]``. ``plant_buffer`` = the plant's step buffer (.plant_kernel.S_*: its flags are set by the caller,
    but the lag's, set here after the first step); ``ints`` (I_*) is advanced in place; ``history`` is the estimate model's delay line (rows of 12). Returns the
    steps taken: fewer than ``max_steps`` when the next would start on the ground."""
    f, tau0, tau1, tau2 = held[HELD_F], held[HELD_TAU], held[HELD_TAU + 1], held[HELD_TAU + 2]
    dt = held[HELD_DT]
    z_ground, vz_ground = held[HELD_GROUND_Z], held[HELD_GROUND_VZ]
    steps, delay = ints[I_STEPS], ints[I_DELAY]
    rows = history.shape[0]
    x = x0
    j = 0
    while j < max_steps:
        if x[2] <= z_ground and x[5] <= vz_ground:
            break
        out = xs[j % 2]
        t0 = (steps + j) * dt  # (QuadrotorPlant.step3's t0: steps * dt_s, the int converted first)
        plant_kernel.fused_step(x, f, tau0, tau1, tau2, t0, plant_buffer, out)
        plant_buffer[plant_kernel.S_LAG_STARTED] = 1.0
        if delay:  # MeasurementNoise.observe
            head = (ints[I_HEAD] + 1) % rows
            ints[I_HEAD] = head
            for k in range(12):
                history[head, k] = out[k]
            filled = ints[I_FILLED] + 1
            ints[I_FILLED] = filled if filled < rows else rows
        x = out
        j += 1
    ints[I_STEPS] = steps + j
    return j


_entries: dict = {}  # the kernel's compiled entry point, made at the first call (one type signature)


def _entry(args: tuple):
    """The kernel's compiled entry (offboard.jit.compiled_entry), typed on scratch copies of ``args``."""
    e = _entries.get("held")
    if e is None:
        x0, plant_buffer, held, ints, history, xs, _ = args
        scratch = (x0.copy(), plant_buffer.copy(), held.copy(), ints.copy(), history.copy(), xs.copy(), 0)
        e = _entries["held"] = compiled_entry(held_steps_kernel, *scratch)
    return e


class HeldSteps:
    """The buffers :func:`held_steps` hands its kernel, made once per plant (every array the kernel reads is one of
    these or one the plant made itself: the compiled entry reads arrays as the types it was compiled for)."""

    def __init__(self, plant, noise):
        self.plant, self.noise = plant, noise
        self.held = np.zeros(7)
        self.ints = np.zeros(4, dtype=np.int64)
        self.xs = np.zeros((2, 12))
        delay = noise.delay_steps if noise is not None else 0
        self.history = noise._history if delay else np.zeros((1, 12))
        self.delay = delay
        p = plant
        self.plant_buffer = p.step_buffer if p.fused else None  # (the rotor airframes: the general step only)


def held_steps(h: HeldSteps, thrust_N: float, torque_N_m: tuple, max_steps: int, ground_z_m: float,
               ground_climb_m_s: float) -> int:
    """Up to ``max_steps`` steps of ``h.plant`` under the held input (each as ``plant.step3`` then
    ``noise.observe``), stopping before one that starts on the ground; returns how many. Only for a fused plant (the
    box (4)) whose disturbance the kernel computes (``kernel_spec()`` not None); else 0 steps, for the caller's
    general way."""
    plant = h.plant
    if h.plant_buffer is None or not plant.fused or max_steps <= 0:
        return 0
    dist = plant.disturbance
    spec = dist.kernel_spec() if hasattr(dist, "kernel_spec") else None
    if spec is None:
        return 0
    plant.set_kernel_disturbance(spec[0], spec)  # (as step3 does)
    x_now = plant.x
    if x_now is not plant._x_made:
        return 0  # set from outside: the general step checks and converts it first
    held, ints, noise = h.held, h.ints, h.noise
    held[HELD_F], held[HELD_TAU], held[HELD_TAU + 1], held[HELD_TAU + 2] = (float(thrust_N), float(torque_N_m[0]),
                                                                             float(torque_N_m[1]),
                                                                             float(torque_N_m[2]))
    held[HELD_DT], held[HELD_GROUND_Z], held[HELD_GROUND_VZ] = plant.dt_s, ground_z_m, ground_climb_m_s
    ints[I_STEPS] = plant.steps
    if h.delay:
        ints[I_HEAD], ints[I_FILLED], ints[I_DELAY] = noise._head, noise._filled, h.delay
    else:
        ints[I_DELAY] = 0
    args = (x_now, h.plant_buffer, held, ints, h.history, h.xs, int(max_steps))
    done = _entry(args)(*args)
    if done:
        x = h.xs[(done - 1) % 2].copy()  # a new array, as every step makes: callers may keep the last state
        plant.x = plant._x_made = x
        plant.steps = int(ints[I_STEPS])
        plant._lag_started = True
        if h.delay:
            noise._head, noise._filled = int(ints[I_HEAD]), int(ints[I_FILLED])
    return done


def warm_up(plant) -> None:
    """Compile the kernel (or load it from numba's cache) on a scratch plant (stepped once; a rotor airframe's, which
    never folds, compiles nothing): one step of it, no delay line."""
    if plant.fused:
        held_steps(HeldSteps(plant, None), 0.0, (0.0, 0.0, 0.0), 1, -1.0, -1.0)
