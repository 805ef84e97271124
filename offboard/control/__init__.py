"""Pure math, no I/O: the SSNN-APPC controller and its baselines.

Where each equation of Liu et al. (2023) lives:

======================  ======================================  =============================
equations               what                                    module
======================  ======================================  =============================
sig^q(x)                signed power (DESIGN 5)                 ``powers.py``
(5)-(9), (48), (49)     self-structuring RBF network            ``ssnn.py``
(18)-(25)               adjustable prescribed performance       ``envelope.py``
(27)-(29)               adaptive fixed-time command filter      ``command_filter.py``
(26), (37)-(38), (41),  SSNN-APPC backstepping cascade          ``cascade.py``
(47)
(66)-(69)               finite-time disturbance observer        ``ftdo.py``
                        baseline
======================  ======================================  =============================

Every controller obeys the contract in ``types.py``: ``update(t, state, reference) -> ControlOutput``.
"""
