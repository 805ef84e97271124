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


def compiled_entry(kernel, *example_args):
    """The compiled entry point of ``kernel`` for the types of ``example_args`` (compiled, or loaded from the cache,
    now), or ``kernel`` itself without JIT.

    Calling the entry point skips the dispatcher: no type inference from the arguments and no choice of overload,
    about 2500 instructions a call (a microsecond per step on the simulated vehicle). It also skips the dispatcher's
    check that the arguments are of the types compiled for: floats and bools are converted as Python would, but an
    array is read as the compiled dtype whatever it holds. So use it only where the caller's own code makes every
    array argument, once, of the example's dtype and layout (the inner loop's integrators and constants)."""
    if not JIT_ENABLED:
        return kernel
    from numba import typeof

    kernel(*example_args)
    return kernel.overloads[tuple(typeof(a) for a in example_args)].entry_point
