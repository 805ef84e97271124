"""Every controller by its CLI name: ``make_controller(name, cfg, dt_s)``."""

from __future__ import annotations

import numpy as np

from ..config import Config
from .types import Controller, Reference, VehicleState

__all__ = ["CONTROLLERS", "make_controller", "warm_up", "with_fast_step"]

CONTROLLERS = ("ssnn-appc", "rbf", "none", "ft-do", "px4-pos")


def with_fast_step(ctrl, cfg: Config, predict):
    """``ctrl`` behind :class:`~offboard.control.estimator.FastStepFrontEnd` when ``[estimator] fast_step_hz`` or
    ``delay_s`` asks for it (the APPC family only: px4-pos and ft-do fly the estimate as it comes), else ``ctrl``.
    ``predict``: the state predictor (:class:`offboard.model.predict.StatePredictorKernel` of the loop's input
    model; injected: this package does no modelling of its own). The offline loop and the service build it alike."""
    from .cascade import SSNNAPPC
    from .estimator import FastStepFrontEnd, KalmanFrontEnd, PointMass

    e = cfg.estimator
    if not (e.fast_step_hz > 0 or e.delay_s > 0):
        return ctrl
    inner, kf = ctrl, None
    if isinstance(ctrl, KalmanFrontEnd):
        inner, kf = ctrl.inner, ctrl.kf
    if not isinstance(inner, SSNNAPPC):
        return ctrl
    m = cfg.model
    return FastStepFrontEnd(inner, predict, e.delay_s, kf, PointMass.of(m), e.blend_s, m.motor_time_constant_s,
                            1.0 / e.fast_step_hz if e.fast_step_hz > 0 else 0.0)


def make_controller(name: str, cfg: Config, dt_s: float | None = None) -> Controller:
    """Build a controller by its CLI name; ``dt_s`` is the control period (default: the scenario's dt)."""
    from .cascade import SSNNAPPC
    from .ftdo import FiniteTimeDOController
    from .px4_pos import PX4PositionController

    if name in ("ssnn-appc", "rbf", "none"):
        ctrl = SSNNAPPC(cfg, {"ssnn-appc": "ssnn"}.get(name, name), dt_s)
        if cfg.estimator.kind == "kalman":  # [estimator]: the APPC cascade sees a Kalman-filtered p, v
            from .estimator import EstimatorParams, KalmanFrontEnd, PointMass
            e = cfg.estimator
            ctrl = KalmanFrontEnd(ctrl, EstimatorParams(e.position_noise_m, e.velocity_noise_m_s, e.jerk_intensity),
                                  PointMass.of(cfg.model))
        if cfg.simplex.enabled:  # [simplex] (issue 21): the px4-pos safety controller and the switch between them
            from .px4_pos import PX4PosParams
            from .simplex import SimplexController
            sx = cfg.simplex
            gains = PX4PosParams(xy_p=sx.safety_xy_p, z_p=sx.safety_z_p, xy_vel_p=sx.safety_xy_vel_p,
                                 xy_vel_i=sx.safety_xy_vel_i, z_vel_i=sx.safety_z_vel_i)
            safety = (FiniteTimeDOController(cfg, dt_s) if sx.safety_controller == "ft-do"
                      else PX4PositionController(cfg, dt_s, gains))
            ctrl = SimplexController(cfg, ctrl, safety, dt_s)
        return ctrl
    if name == "ft-do":
        return FiniteTimeDOController(cfg, dt_s)
    if name == "px4-pos":
        return PX4PositionController(cfg, dt_s)
    raise ValueError(f"unknown controller {name!r}; expected one of {', '.join(CONTROLLERS)}")


def warm_up(ctrl: Controller) -> None:
    """Compile the controller's kernels (or load them from numba's cache) by flying two steps on a hovering state,
    then reset it: the first step of a real flight must not pay for a compile. Pure: no I/O but numba's cache."""
    state, ref = VehicleState(), Reference()
    state.position_m[:] = ref.position_m[:] = np.array([0.0, 0.0, 1.0])
    for k in range(2):
        ctrl.update(0.001 * k, state, ref)
    ctrl.internals()
    ctrl.reset()
