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


def _scipy_blas_present() -> None:
    """numba's import-time BLAS probe, without importing ``scipy.linalg``.

    numba's first compilation or cache load (its registry refresh) imports
    ``numba.np.arraymath``, whose module body calls ``ensure_blas()`` only to
    learn whether ``np.dot`` and friends may use BLAS; that imports the whole of
    ``scipy.linalg`` (0.15-0.3 s, more than ``import numpy``) in every process
    that runs a kernel, although no rths kernel uses BLAS. This probe answers
    the same question from the files scipy installed. Raises ImportError (as
    numba's probe does) when scipy's ``cython_blas`` is not there.
    """
    import importlib.util

    spec = importlib.util.find_spec("scipy")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("scipy is not installed")
    for root in spec.submodule_search_locations:
        linalg = os.path.join(root, "linalg")
        if os.path.isdir(linalg) and any(n.startswith("cython_blas.") for n in os.listdir(linalg)):
            return
    raise ImportError("scipy.linalg.cython_blas is not installed")


def _load_arraymath_without_scipy_linalg() -> None:
    """Import ``numba.np.arraymath`` with :func:`_scipy_blas_present` as its BLAS probe.

    The probe is swapped in for that import only: numba's linear-algebra code,
    when a kernel does use it, calls the real ``ensure_blas`` (which imports
    ``scipy.linalg.cython_blas`` then). Any numba without this layout is left as
    it is (the probe is an optimisation, never a requirement).
    """
    import sys

    if "numba.np.arraymath" in sys.modules:
        return
    try:
        from numba.np import linalg
    except ImportError:  # pragma: no cover - another numba layout
        return
    real = getattr(linalg, "ensure_blas", None)
    if real is None:  # pragma: no cover - another numba layout
        return
    linalg.ensure_blas = _scipy_blas_present
    try:
        import numba.np.arraymath  # noqa: F401
    finally:
        linalg.ensure_blas = real


if not PURE_PYTHON:
    try:
        from numba import njit as _njit
    except ImportError:  # pragma: no cover - numba is a dependency of rths
        PURE_PYTHON = True
    else:
        _load_arraymath_without_scipy_linalg()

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
