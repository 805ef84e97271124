"""The hover thrust learned in flight (issue 20), after PX4's mc_hover_thrust_estimator: pure math, no I/O.

Why: the service turns its thrust (N) into the 0..1 of SET_ATTITUDE_TARGET by the file's thrust_max_N. On a
vehicle whose thrust differs from the file by 21 %, hover settled 0.24 m off. PX4 does not assume its hover thrust,
it learns it (PX4/PX4-Autopilot ``src/modules/mc_hover_thrust_estimator/zero_order_hover_thrust_ekf.{hpp,cpp}``,
M. Bresciani): a one-state Kalman filter,

    state Th (the normalised thrust that hovers), constant:   Th[k+1] = Th[k] + v,  v ~ N(0, Q)
    measurement: the vertical acceleration (up),              a_z = g T_z / Th - g + w,  w ~ N(0, R)
    H = -g T_z / Th^2

``predict``: P += Q dt^2 (Q = HTE_HT_NOISE^2, as the source writes it); ``fuse``: the innovation a_z - (g T_z / Th - g),
its variance S = max(H P H + R, R), the gate (NIS / HTE_ACC_GATE^2 < 1), K = P H / S, Th within [0.1, 0.9] and P
within [1e-10, 1]; measurements the gate refuses while the low-passed signed test ratio exceeds 0.2 bump P by
1e3 Q dt (the recovery); R is learned from the residual (Akhlaghi et al. 2017: R = (1 - a) R + a (r^2 + H P H),
within [1, 400], a from a 2 s time constant; the residual's bias removed by a 1 s low-pass). Constants as in the
source: R starts at 5 (m/s^2)^2, the gate 3 SD.

How the service uses it (``SetpointEncoder``, ``[setpoint] hover_thrust_estimator``; OURS): T_z is the thrust it
sent times cos(phi) cos(theta) of the measured attitude (PX4: the thrust setpoint's vertical component), a_z the
derivative of the vertical velocity estimate; both pass through the same first-order low-pass
(``ACC_LOWPASS_S``, OURS: the velocity estimate is differenced, and the same lag on both keeps them in step).
The thrust sent is then thrust_N * Th / (m g): m g maps to the learned hover thrust, not to the file's.
"""

from __future__ import annotations

import math

__all__ = ["HoverThrustEstimator", "ACC_LOWPASS_S"]

ACC_LOWPASS_S = 0.05  # OURS: the low-pass on the differenced vertical velocity and on T_z (module docstring)


class HoverThrustEstimator:
    """PX4's ZeroOrderHoverThrustEkf (module docstring). ``hover0``: the initial hover thrust (normalised),
    ``process_noise``: HTE_HT_NOISE, ``err_init``: HTE_HT_ERR_INIT, ``g``: m/s^2."""

    GATE = 3.0  # HTE_ACC_GATE
    LPF_S = 1.0  # _lpf_time_constant
    NOISE_LEARNING_S = 2.0  # _noise_learning_time_constant
    HOVER_MIN, HOVER_MAX = 0.1, 0.9

    def __init__(self, hover0: float, process_noise: float = 0.0036, err_init: float = 0.1, g: float = 9.80665,
                 acc_var0: float = 5.0):
        self.g = float(g)
        self.hover0 = min(max(float(hover0), self.HOVER_MIN), self.HOVER_MAX)
        self.process_var = float(process_noise) ** 2
        self.err_init = float(err_init)
        self.acc_var0 = float(acc_var0)
        self.reset()

    def reset(self) -> None:
        self.hover = self.hover0
        self.state_var = self.err_init ** 2
        self.acc_var = self.acc_var0
        self.dt = 0.02
        self.residual_lpf = 0.0
        self.test_ratio_lpf = 0.0
        self.fused = self.rejected = 0

    def predict(self, dt: float) -> None:
        if dt > 0.0 and math.isfinite(dt):
            self.state_var += self.process_var * dt * dt
            self.dt = dt

    def fuse(self, acc_z: float, thrust_z: float) -> None:
        """One measurement: the vertical acceleration (m/s^2, up) at the vertical normalised thrust thrust_z.
        A non-finite one is ignored."""
        if not (math.isfinite(acc_z) and math.isfinite(thrust_z)):
            return
        g, th = self.g, self.hover
        H = -g * thrust_z / (th * th)
        innov_var = max(H * self.state_var * H + self.acc_var, self.acc_var)
        innov = acc_z - (g * thrust_z / th - g)
        K = self.state_var * H / innov_var
        ratio = innov * innov / (self.GATE * self.GATE * innov_var)
        residual = innov
        if ratio < 1.0:
            self.hover = min(max(th + K * innov, self.HOVER_MIN), self.HOVER_MAX)
            self.state_var = min(max((1.0 - K * H) * self.state_var, 1e-10), 1.0)
            residual = acc_z - (g * thrust_z / self.hover - g)
            self.fused += 1
        else:
            self.rejected += 1
            if abs(self.test_ratio_lpf) > 0.2:
                self.state_var += 1e3 * self.process_var * self.dt
        dt = self.dt
        a = dt / (self.LPF_S + dt)
        self.residual_lpf = (1.0 - a) * self.residual_lpf + a * residual
        self.test_ratio_lpf = (1.0 - a) * self.test_ratio_lpf + a * min(max(math.copysign(ratio, innov), -1.0), 1.0)
        a = dt / (self.NOISE_LEARNING_S + dt)
        r = residual - self.residual_lpf
        self.acc_var = min(max((1.0 - a) * self.acc_var + a * (r * r + H * self.state_var * H), 1.0), 400.0)

    def scale(self) -> float:
        """The factor on the file's normalised thrust: the learned hover thrust over the initial one."""
        return self.hover / self.hover0
