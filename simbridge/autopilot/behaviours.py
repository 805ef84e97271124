"""What the vehicle does in each mode (a :class:`Behaviour`), and the thrust and torques that come of it each step:
the glue between the autopilot's state and its inner loops (:mod:`simbridge.inner_loop`).

A personality maps its modes onto behaviours (``MODE_BEHAVIOUR`` in ``px4.py`` / ``ardupilot.py``);
:meth:`BehavioursMixin.actuation` then runs the position cascade (hold, land, takeoff, RTL), the attitude/rate loop
under an offboard setpoint, or nothing.
"""

from __future__ import annotations

import dataclasses
import math
from enum import Enum

import numpy as np

from offboard.mavlink.protocol import AttitudeMask
from offboard.model import frames
from offboard.model.stock_loops import ATTITUDE_LOOP_DIVIDER, mixer_authority

from ..inner_loop import AttitudeRateController, InnerLoopGains, PositionHold, level_quaternion_ned
from ..options import STOCK_PARAMS
from .setpoints import KIND_ACTUATOR, KIND_ATTITUDE, KIND_RATES, Setpoint

__all__ = ["Behaviour", "BehavioursMixin", "ATTITUDE_LOOP_DIVIDER", "TAKEOFF_DONE_TOLERANCE_M", "RTL_HOME_RADIUS_M"]


class Behaviour(str, Enum):
    """What a mode does in the sim, independent of personality."""

    OFFBOARD = "offboard"  # setpoints steer (PX4 OFFBOARD, ArduCopter guided angle/rate control)
    HOLD = "hold"  # hold the captured position and yaw
    LAND = "land"  # descend at the land speed
    TAKEOFF = "takeoff"  # climb to the takeoff altitude above home
    RTL = "rtl"  # fly back over home at the current altitude
    TERMINATE = "terminate"  # motors off
    LEVEL_ZERO_THRUST = "level-zero-thrust"  # ArduCopter STABILIZE without a pilot: level, throttle 0


# the behaviours as module globals for the per-step code (a member read off its Enum class costs about 60 ns more
# than a global on Python 3.11; actuation and the personalities' per-step hooks run every plant step)
OFFBOARD, HOLD, LAND, TAKEOFF, RTL, TERMINATE, LEVEL_ZERO_THRUST = (
    Behaviour.OFFBOARD, Behaviour.HOLD, Behaviour.LAND, Behaviour.TAKEOFF, Behaviour.RTL, Behaviour.TERMINATE,
    Behaviour.LEVEL_ZERO_THRUST)

# modes that fly the position cascade to a target captured on entry
POSITION_BEHAVIOURS = frozenset({Behaviour.HOLD, Behaviour.LAND, Behaviour.RTL, Behaviour.TAKEOFF})
# of those, the ones that keep the motors at idle while on the ground
IDLE_ON_GROUND = frozenset({Behaviour.HOLD, Behaviour.LAND, Behaviour.RTL})

# ATTITUDE_LOOP_DIVIDER (offboard.model.stock_loops, OURS): the attitude loop every 4th plant step, the rate loop every
# step. A change of control (rates or actuators -> attitude) is acted on at once.
# OURS: a takeoff is complete within this height (m) of its target; RTL descends within this distance (m) of home
TAKEOFF_DONE_TOLERANCE_M = 0.1
RTL_HOME_RADIUS_M = 0.5

# ATTITUDE_TARGET's type_mask says which loop ran last: attitude (q and the rate setpoint are both meaningful),
# rates only, or neither (actuator control)
TM_ATTITUDE_LOOP = 0
TM_RATE_LOOP = int(AttitudeMask.ATTITUDE_IGNORE)
TM_ACTUATORS = int(AttitudeMask.ATTITUDE_IGNORE | AttitudeMask.RATES_IGNORE)

ZERO3 = (0.0, 0.0, 0.0)

# parameters of both personalities that set the rate-loop bandwidth (OURS; see inner_loop.InnerLoopGains)
RATE_BANDWIDTH_PARAMS = ("SIM_RATE_BW_RP", "SIM_RATE_BW_Y")


class BehavioursMixin:
    """Owns :attr:`behaviour`, the hold target, the inner loops (:attr:`att`, :attr:`pos`) and what they last
    commanded (``last_*``, reported in ATTITUDE_TARGET / ACTUATOR_CONTROL_TARGET).

    The personality supplies :attr:`ATTITUDE_P_PARAMS` / :attr:`RATE_MAX_PARAMS` (its names of the inner-loop
    gains) and the hooks :meth:`takeoff_altitude`, :meth:`land_speed`, :meth:`thrust_newtons`,
    :meth:`offboard_actuation`."""

    ATTITUDE_P_PARAMS: tuple[str, ...] = ()  # roll, pitch, yaw attitude P (1/s)
    RATE_MAX_PARAMS: tuple[str, ...] = ()  # roll, pitch, yaw body-rate limits (deg/s)

    def _init_behaviours(self, behaviour: Behaviour) -> None:
        m = self.model
        self.behaviour = behaviour
        self.pos = PositionHold(m.mass_kg, m.gravity_m_s2, m.thrust_max_N)
        self.att = self.make_inner_loop()
        self.hold_target: np.ndarray | None = None
        self.hold_yaw = 0.0
        self.last_q_sp = tuple(self.vehicle.quaternion_ned())
        self.last_rate_sp = np.zeros(3)
        self._att_rate_sp = np.zeros(3)
        self.last_thrust_norm = 0.0
        self.last_type_mask = TM_ATTITUDE_LOOP
        self.last_torque_norm = ZERO3

    # ----------------------------------------------------------------------------------------------- inner loops
    def inner_loop_profile(self) -> str:
        """``[simbridge] inner_loop`` of the vehicle's configuration: "stiff" (the paper frame's) or "stock"."""
        return self.vehicle.cfg.simbridge.inner_loop

    def inner_loop_params(self) -> tuple[str, ...]:
        """The parameters whose PARAM_SET rebuilds the inner loop."""
        if self.inner_loop_profile() == "stock":
            return tuple(STOCK_PARAMS[self.personality]) + self.RATE_MAX_PARAMS
        return self.ATTITUDE_P_PARAMS + self.RATE_MAX_PARAMS + RATE_BANDWIDTH_PARAMS

    def torque_authority(self) -> np.ndarray:
        """N m per unit of the stock loop's normalised torque: the personality's mixer normalisation on the plant's
        rotors (``rotors.normalised_torque_authority``); without rotors (the box (4)), the box."""
        return mixer_authority(self.model, self.personality)

    def make_stock_loop(self, gains: InnerLoopGains) -> AttitudeRateController:
        """Personality hook: the stock attitude/rate loop with the current parameters."""
        raise NotImplementedError

    def make_inner_loop(self) -> AttitudeRateController:
        """The attitude/rate controller with the gains of the current parameters."""
        names = self.ATTITUDE_P_PARAMS
        if self.inner_loop_profile() == "stock":
            g = InnerLoopGains(attitude_p=tuple(self.param(n) for n in names),
                               rate_max_rad_s=tuple(math.radians(self.param(n)) for n in self.RATE_MAX_PARAMS))
            return self.make_stock_loop(g)
        g = InnerLoopGains()
        if names and all(n in self.params for n in names):
            bw_rp, bw_y = (self.param(n) for n in RATE_BANDWIDTH_PARAMS)
            g = dataclasses.replace(g, attitude_p=tuple(self.param(n) for n in names),
                                    rate_bandwidth=(bw_rp, bw_rp, bw_y),
                                    rate_max_rad_s=tuple(math.radians(self.param(n)) for n in self.RATE_MAX_PARAMS))
        return AttitudeRateController(self.model.inertia_kg_m2, self.model.torque_max_N_m, g)

    # ----------------------------------------------------------------------------------------- personality hooks
    def takeoff_altitude(self) -> float:
        """Takeoff altitude above home (m)."""
        raise NotImplementedError

    def land_speed(self) -> float:
        """Descent speed (m/s) of the land behaviour."""
        raise NotImplementedError

    def thrust_newtons(self, sp: Setpoint) -> float:
        """What a setpoint's normalised thrust means, in newtons (PX4: thrust / thrust_max)."""
        return sp.thrust * self.model.thrust_max_N

    # ------------------------------------------------------------------------------------------------ transitions
    def enter_behaviour(self, b: Behaviour) -> None:
        """Set what the vehicle does; (re)captures hold targets at the current state (a takeoff's at
        :meth:`takeoff_altitude` above home)."""
        x = self.vehicle.x
        self.behaviour = b
        if b in POSITION_BEHAVIOURS:
            self.hold_target = x[0:3].copy()
            self.hold_yaw = float(x[8])
            self.pos.reset()
            if b is Behaviour.TAKEOFF:
                home_up = frames.ned_to_enu(self.home_ned)
                self.hold_target[2] = home_up[2] + self.takeoff_altitude()
        if b is Behaviour.OFFBOARD:
            self.att.reset()

    def takeoff_reached(self) -> bool:
        return abs(self.vehicle.x[2] - self.hold_target[2]) < TAKEOFF_DONE_TOLERANCE_M

    def over_home(self) -> bool:
        home_up = frames.ned_to_enu(self.home_ned)
        return math.hypot(self.vehicle.x[0] - home_up[0], self.vehicle.x[1] - home_up[1]) < RTL_HOME_RADIUS_M

    # -------------------------------------------------------------------------------------------------- actuation
    def actuation(self, on_ground: bool | None = None) -> tuple[float, np.ndarray]:
        """Thrust (N) and paper torques (N m) for this step. Never non-finite (the plant saturates them too).
        ``on_ground``: what :meth:`tick` of this step returned (None: asked of the vehicle here)."""
        v = self.vehicle
        if not self.armed or self.behaviour is TERMINATE:
            self.last_thrust_norm = 0.0
            self.att.reset()
            return 0.0, np.zeros(3)
        if on_ground is None:
            on_ground = v.on_ground()
        b = self.behaviour
        if b is OFFBOARD:
            out = self.offboard_actuation(on_ground)
            if out is not None:
                return self._finite_or_zero(*out)
            b = HOLD
        if b is LEVEL_ZERO_THRUST:
            return self._finite_or_zero(*self.attitude_control(level_quaternion_ned(v.yaw_ned()), 0.0, on_ground))
        if on_ground and b in IDLE_ON_GROUND:
            # landed: motors at idle, no lift
            self.last_thrust_norm = 0.0
            self.att.reset()
            self.last_q_sp = tuple(v.quaternion_ned())
            return 0.0, np.zeros(3)
        # position-controlled autopilot modes
        x = v.x
        target = self.hold_target if self.hold_target is not None else x[0:3]
        vz_sp = None
        p_sp = target
        if b is LAND:
            vz_sp = -self.land_speed()
        elif b is RTL:
            home_up = frames.ned_to_enu(self.home_ned)
            p_sp = np.array([home_up[0], home_up[1], target[2]])
        thrust_N, euler_d = self.pos.update(x, p_sp, self.hold_yaw, v.dt_s, vz_sp=vz_sp)
        q_sp = tuple(frames.paper_euler_to_ned_quaternion(euler_d))
        return self._finite_or_zero(*self.attitude_control(q_sp, thrust_N, on_ground))

    def _finite_or_zero(self, thrust_N, torque):
        isf = math.isfinite  # (three scalar checks: np.all(np.isfinite(.)) costs 2 us every step)
        if not (isf(thrust_N) and isf(torque[0]) and isf(torque[1]) and isf(torque[2])):
            self.warn_limited("nonfinite_actuation", "internal: non-finite actuation replaced by zero")
            return 0.0, np.zeros(3)
        return thrust_N, torque

    def attitude_control(self, q_sp, thrust_N: float, on_ground: bool, ff_frd=ZERO3):
        """Attitude loop at 1/ATTITUDE_LOOP_DIVIDER of the step rate (PX4: attitude at the estimator rate, rates at
        the gyro rate), rate loop every step."""
        v, att = self.vehicle, self.att
        plant = v.plant
        x = plant.x
        if plant.steps % ATTITUDE_LOOP_DIVIDER == 0 or self.last_type_mask != TM_ATTITUDE_LOOP:
            self._att_rate_sp = att.attitude_to_rates(v.quaternion_ned_wxyz(), q_sp, ff_frd)
        rate_sp = self._att_rate_sp
        torque = att.state_rates_to_torque(x, rate_sp, plant.dt_s, on_ground)
        self.last_q_sp, self.last_rate_sp = tuple(q_sp), rate_sp
        self.last_thrust_norm = thrust_N / self.model.thrust_max_N
        self.last_type_mask = TM_ATTITUDE_LOOP
        return thrust_N, torque

    def rate_control(self, rates_frd, thrust_N: float, on_ground: bool):
        x = self.vehicle.x
        rates_frd = self.att.shape_rate_setpoint(rates_frd, self.vehicle.dt_s)
        torque = self.att.state_rates_to_torque(x, rates_frd, self.vehicle.dt_s, on_ground)
        self.last_rate_sp = self.att.last_rate_sp_frd
        self.last_q_sp_of(None)  # the vehicle's own attitude, read when a message needs it
        self.last_thrust_norm = thrust_N / self.model.thrust_max_N
        self.last_type_mask = TM_RATE_LOOP
        return thrust_N, torque

    def actuator_control(self, sp: Setpoint, thrust_N: float):
        """Thrust (N) and paper torques (N m, a tuple of floats) of an actuator setpoint: group 0 controls are
        FRD-signed roll/pitch/yaw, the paper's channels FLU (docs/frames.md), times tau_max of (4) (the arithmetic of
        ``frames.frd_to_flu(c) * torque_max_N_m``, on floats)."""
        c = sp.torque_norm_frd
        tm = self.model.torque_max_N_m
        torque = (c[0] * tm[0], -c[1] * tm[1], -c[2] * tm[2])
        self.last_torque_norm = tuple(c)
        self.last_thrust_norm = sp.thrust
        self.last_q_sp_of(None)  # the vehicle's own attitude, read when a message needs it
        self.last_rate_sp = ZERO3
        self.last_type_mask = TM_ACTUATORS
        return thrust_N, torque

    # the attitude reported in ATTITUDE_TARGET under rate or actuator control: the vehicle's own, computed when a
    # message needs it (the state array it comes from is replaced, not changed, at every plant step)
    @property
    def last_q_sp(self) -> tuple:
        q = self._last_q_sp
        if q is None:
            state = self._last_q_state if self._last_q_state is not None else self.vehicle.sensed()
            q = self._last_q_sp = tuple(frames.paper_euler_to_ned_quaternion(state[6:9]).tolist())
        return q

    @last_q_sp.setter
    def last_q_sp(self, q: tuple) -> None:
        self._last_q_sp = q

    def last_q_sp_of(self, sensed_state: np.ndarray | None) -> None:
        """ATTITUDE_TARGET's q = the attitude of ``sensed_state`` (the 12-vector of ``SimVehicle.sensed``); None:
        the vehicle's sensed attitude when a message reads it (no estimate drawn at every plant step for nothing)."""
        self._last_q_sp = None
        self._last_q_state = sensed_state

    def offboard_actuation(self, on_ground: bool):
        """Thrust and torques under the current setpoint, or None (no setpoint: the caller holds)."""
        sp = self.setpoint
        if sp is None:
            return None
        thrust_N = self.thrust_newtons(sp)
        kind = sp.kind
        if kind is KIND_ATTITUDE:
            return self.attitude_control(sp.q, thrust_N, on_ground, sp.rates_frd)
        if kind is KIND_RATES:
            return self.rate_control(sp.rates_frd, thrust_N, on_ground)
        if kind is KIND_ACTUATOR:
            return self.actuator_control(sp, thrust_N)
        return None
