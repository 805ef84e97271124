"""Pure math, no I/O: the SSNN-APPC controller and its baselines.

Where each equation of Liu et al. (2023) lives:

======================  ======================================  =============================
equations               what                                    module
======================  ======================================  =============================
sig^q(x), (4)           signed power (docs/design.md §5), saturation     ``numerics.py``
(5)-(9), (48), (49)     self-structuring RBF network            ``ssnn.py``
(18)-(25)               adjustable prescribed performance       ``envelope.py``
(27)-(29)               adaptive fixed-time command filter      ``command_filter.py``
(37)-(38)               attitude extraction                     ``attitude.py``
(26), (41), (47)        SSNN-APPC backstepping cascade          ``cascade.py``
(66)-(69)               finite-time disturbance observer        ``ftdo.py``
                        baseline
-                       ``px4-pos``: PX4's mc_pos_control (P    ``px4_pos.py``
                        position, PID velocity, ControlMath's
                        thrust to attitude, MPC_* limits)
-                       PX4's mc_att_control and                ``px4_att.py``
                        mc_rate_control, for px4-pos
-                       the kernels' named argument bundles,    ``bundles.py``
                        passed flat into compiled code
======================  ======================================  =============================

Every controller obeys the contract in ``types.py``: ``update(t, state, reference) -> ControlOutput`` and
``internals() -> Internals``; ``registry.make_controller(name, cfg)`` builds one by its CLI name.
"""
