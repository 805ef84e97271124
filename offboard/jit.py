"""Optional compilation of the numeric kernels with numba.

The controller's step-time target (25 us, see ``bench/``) is out of reach of NumPy on 3-element vectors, so the
kernels in ``offboard/control`` and the plant are plain Python over scalars and small arrays, compiled by numba.
Set ``OFFBOARD_NO_JIT=1`` to run exactly the same code uncompiled (debugging, coverage, or the baseline in
``bench/bench_step.py``).
"""

from __future__ import annotations

import os

JIT_ENABLED = os.environ.get("OFFBOARD_NO_JIT", "") not in ("1", "true", "yes")

if JIT_ENABLED:
    from numba import njit as _numba_njit
    from numba.extending import register_jitable as _register_jitable

    def njit(func):
        """Compile ``func`` in nopython mode, cached on disk next to the module."""
        return _numba_njit(cache=True, nogil=True)(func)

    def jitable(func):
        """``func`` stays plain Python for Python callers, and is compiled into the kernels that call it: one
        definition of a helper that both the interpreter and a kernel use (no dispatch cost, no compile at a Python
        call)."""
        return _register_jitable(func)

else:

    def njit(func):
        """``OFFBOARD_NO_JIT=1``: leave ``func`` as plain Python."""
        return func

    def jitable(func):
        """``OFFBOARD_NO_JIT=1``: leave ``func`` as plain Python."""
        return func
