"""How the per-step physics functions are compiled.

The physics kernels (:mod:`rths.physics.boucwen`, :mod:`rths.physics.integrators`,
:mod:`rths.physics.actuators`) are plain Python written in the subset of the language
that numba compiles. Inside the rths package they are compiled with
``numba.njit`` so that the native engine runs them in a tight machine-code
loop. The FMUs bundle the very same source files with a copy of this module
in which :func:`kernel` is the identity, so an FMU needs nothing but the
standard library in its host and starts without a JIT compilation.

Setting the environment variable ``RTHS_PURE_PYTHON=1`` makes the package use
the plain functions too (useful for debugging and for coverage).
"""

import os

PURE_PYTHON = bool(os.environ.get("RTHS_PURE_PYTHON"))

if not PURE_PYTHON:
    try:
        from numba import njit as _njit
    except ImportError:  # pragma: no cover - numba is a dependency of rths
        PURE_PYTHON = True

if PURE_PYTHON:

    def kernel(func):
        """Return ``func`` unchanged (pure-Python kernels)."""
        return func

else:

    def kernel(func):
        """Compile ``func`` with numba (nopython mode, on-disk cache).

        The kernels never allocate, so numba's reference-counting runtime is
        switched off: it would otherwise cost locked increments on every array
        argument of every per-step call (measured: 5x slower linear runs).
        """
        return _njit(cache=True, nogil=True, _nrt=False)(func)
