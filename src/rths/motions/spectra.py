"""Linear elastic response of a damped SDOF oscillator to ground acceleration.

The ground acceleration is taken to vary linearly between samples, and for that
excitation the response is computed exactly: this is the Nigam--Jennings
(1969) recurrence, the "piecewise exact" method of Chopra, *Dynamics of
Structures*, Section 5.2. Relative displacement :math:`u` obeys

.. math:: \\ddot u + 2\\zeta\\omega\\dot u + \\omega^2 u = -\\ddot u_g(t).

Here the recurrence is written in the oscillator's complex modal coordinate
:math:`w = v + (\\zeta\\omega + i\\omega_D)\\,u`, for which the state equation
decouples into :math:`\\dot w = \\lambda w + p(t)` with
:math:`\\lambda = -\\zeta\\omega + i\\omega_D` and :math:`p = -\\ddot u_g`. One step
of length :math:`h` is then

.. math:: w_{k+1} = e^{\\lambda h} w_k + \\gamma_0 p_k + \\gamma_1 p_{k+1},
          \\qquad u_k = \\operatorname{Im}(w_k) / \\omega_D,

which is algebraically the same exact map as the real 2x2 Nigam--Jennings
coefficients (the tests check it against the matrix exponential), but costs
one complex multiply-add per step and period, so the time loop runs once with
numpy arrays over all periods at once.

Because the excitation is known between samples, the peak is not limited to
the sample instants: when a period is shorter than ``_POINTS_PER_PERIOD``
record steps, the exact response is also evaluated at equally spaced instants
inside every step (at most ``_MAX_SUBSTEPS`` per step), so the sampled peak is
within about 0.2 % of the continuous one.

Units: acceleration in m/s², time in s; spectral ordinates are returned in g
(standard gravity, 9.80665 m/s²).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from ..errors import RthsInputError, require_positive

#: Standard gravity [m/s²].
STANDARD_GRAVITY = 9.80665

# With N evaluation points per period the worst-case sampled peak of a sinusoid
# is cos(pi/N) of the true one: 50 points -> 0.2 % low at most.
_POINTS_PER_PERIOD = 50
# Periods far below the record step respond quasi-statically (u = -a_g/w^2,
# peaking at the samples); more sub-points there only cost time.
_MAX_SUBSTEPS = 64
# Keep the (steps x periods) work arrays below ~32 MB each.
_MAX_BLOCK_ELEMENTS = 2_000_000

__all__ = [
    "STANDARD_GRAVITY",
    "response_spectrum",
    "sdof_displacement",
]


def _phi1(z: np.ndarray) -> np.ndarray:
    """(exp(z) - 1) / z, accurate for small |z| (expm1 avoids the cancellation)."""
    return np.expm1(z) / z


def _phi2(z: np.ndarray) -> np.ndarray:
    """(exp(z) - 1 - z) / z**2, by its Taylor series where the direct form cancels."""
    z = np.asarray(z, dtype=np.complex128)
    out = np.empty_like(z)
    small = np.abs(z) < 0.5
    zs = z[small]
    # sum_{k>=0} z^k / (k+2)!; 20 terms reach 0.5^20/22! ~ 1e-27.
    term = np.full_like(zs, 0.5)
    acc = term.copy()
    for k in range(1, 20):
        term = term * zs / (k + 2)
        acc = acc + term
    out[small] = acc
    zl = z[~small]
    # |z| >= 0.5: the relative rounding error is below ~4 eps here.
    out[~small] = (np.expm1(zl) - zl) / (zl * zl)
    return out


def _check_inputs(
    acceleration_ms2: ArrayLike, dt: float, damping: float
) -> tuple[np.ndarray, float, float]:
    acc = np.asarray(acceleration_ms2, dtype=np.float64)
    if acc.ndim != 1 or acc.size == 0:
        raise RthsInputError(f"acceleration must be a non-empty 1-D array, got shape {acc.shape}")
    if not np.all(np.isfinite(acc)):
        i = int(np.flatnonzero(~np.isfinite(acc))[0])
        raise RthsInputError(f"acceleration has a non-finite value at sample {i}")
    dt = require_positive("dt", dt)
    damping = float(damping)
    if not (0.0 <= damping < 1.0):
        raise RthsInputError(f"damping must be in [0, 1), got {damping!r}")
    return acc, dt, damping


def _modal_constants(period: np.ndarray, damping: float) -> tuple[np.ndarray, np.ndarray]:
    """Circular frequency omega [rad/s] and modal eigenvalue lambda [1/s]."""
    omega = 2.0 * np.pi / period
    omega_d = omega * math.sqrt(1.0 - damping * damping)
    return omega, -damping * omega + 1j * omega_d


def _peak_displacement(p: np.ndarray, dt: float, period: np.ndarray, damping: float) -> np.ndarray:
    """max |u| [m] over time for each period (> 0), for excitation p = -a_g [m/s²]."""
    n = p.size
    omega, lam = _modal_constants(period, damping)
    omega_d = lam.imag
    peak = np.zeros(period.size)
    if n < 2:
        # A single sample defines no interval: the oscillator starts at rest
        # and nothing happens.
        return peak
    z = lam * dt
    e_step = np.exp(z)
    g1 = dt * _phi2(z)
    g0 = dt * _phi1(z) - g1

    # Points inside each step at which the exact solution is evaluated too.
    substeps = np.minimum(np.ceil(_POINTS_PER_PERIOD * dt / period), _MAX_SUBSTEPS)
    substeps = np.maximum(substeps, 1).astype(np.int64)

    # The whole history of w is kept, for the in-step evaluation; the forcing
    # terms are computed for all steps at once, so the Python loop does only
    # one complex multiply-add per step.
    w_hist = np.empty((n, period.size), dtype=np.complex128)
    w_hist[0] = 0.0
    forcing = np.multiply.outer(p[:-1], g0)
    forcing += np.multiply.outer(p[1:], g1)
    w = np.zeros(period.size, dtype=np.complex128)
    for k in range(n - 1):
        w = e_step * w
        w += forcing[k]
        w_hist[k + 1] = w
    del forcing
    peak = np.max(np.abs(w_hist.imag), axis=0) / omega_d

    # In-step points: w(t_k + tau) = e^{lam tau} w_k + tau phi1 p_k + tau^2 phi2 beta_k,
    # with beta_k the slope of p over step k.
    max_sub = int(substeps.max())
    if max_sub > 1:
        p0 = p[:-1, None]
        slope = (np.diff(p) / dt)[:, None]
        for j in range(1, max_sub):
            active = np.flatnonzero(substeps > j)
            tau = j * dt / substeps[active]
            zt = lam[active] * tau
            w_mid = np.exp(zt) * w_hist[:-1, active]
            w_mid += p0 * (tau * _phi1(zt))
            w_mid += slope * (tau * tau * _phi2(zt))
            peak_mid = np.max(np.abs(w_mid.imag), axis=0) / omega_d[active]
            peak[active] = np.maximum(peak[active], peak_mid)
    return peak


def response_spectrum(
    acceleration_ms2: ArrayLike,
    dt: float,
    periods: ArrayLike,
    damping: float = 0.05,
) -> np.ndarray:
    """Pseudo-spectral acceleration of a ground-acceleration record.

    Parameters
    ----------
    acceleration_ms2 : array_like, shape (n,)
        Ground acceleration [m/s²], uniformly sampled with step ``dt``,
        starting from rest, linear between samples.
    dt : float
        Sampling step [s], > 0.
    periods : array_like
        Oscillator periods [s], >= 0, any shape. A period of 0 gives the peak
        ground acceleration (the rigid-oscillator limit).
    damping : float, optional
        Damping ratio [-], in [0, 1). Default 0.05.

    Returns
    -------
    numpy.ndarray
        Sa = omega² max|u| / g [g], with the shape of ``periods``.

    Raises
    ------
    RthsInputError
        Non-finite or empty acceleration, dt <= 0, negative or non-finite
        periods, damping outside [0, 1).

    Notes
    -----
    Exact for piecewise-linear excitation (Nigam--Jennings); see the module
    docstring. The run is not extended past the record: the free vibration
    after the last sample is not included (as in usual practice).
    """
    acc, dt, damping = _check_inputs(acceleration_ms2, dt, damping)
    per = np.asarray(periods, dtype=np.float64)
    shape = per.shape
    per = per.ravel()
    if not np.all(np.isfinite(per)) or np.any(per < 0.0):
        raise RthsInputError(f"periods must be finite and >= 0, got {per.tolist()!r}")
    sa = np.empty(per.size)
    rigid = per == 0.0
    sa[rigid] = np.max(np.abs(acc)) / STANDARD_GRAVITY
    idx = np.flatnonzero(~rigid)
    if idx.size:
        p = -acc
        # Blocks of periods bound the memory of the (steps x periods) arrays.
        block = max(1, _MAX_BLOCK_ELEMENTS // acc.size)
        for start in range(0, idx.size, block):
            sel = idx[start : start + block]
            umax = _peak_displacement(p, dt, per[sel], damping)
            omega = 2.0 * np.pi / per[sel]
            sa[sel] = omega * omega * umax / STANDARD_GRAVITY
    return sa.reshape(shape)


def sdof_displacement(
    acceleration_ms2: ArrayLike,
    dt: float,
    period: float,
    damping: float = 0.05,
) -> np.ndarray:
    """Relative displacement history of a linear SDOF oscillator, at the samples.

    Parameters
    ----------
    acceleration_ms2 : array_like, shape (n,)
        Ground acceleration [m/s²], step ``dt``, linear between samples.
    dt : float
        Sampling step [s], > 0.
    period : float
        Oscillator period [s], > 0.
    damping : float, optional
        Damping ratio [-], in [0, 1). Default 0.05.

    Returns
    -------
    numpy.ndarray, shape (n,)
        Relative displacement u(t_k) [m], starting from rest (u = v = 0 at t = 0).
        Exact for the piecewise-linear excitation, up to rounding.
    """
    acc, dt, damping = _check_inputs(acceleration_ms2, dt, damping)
    period = require_positive("period", period)
    _, lam = _modal_constants(np.array([period]), damping)
    z = lam[0] * dt
    e_step = complex(np.exp(z))
    g1 = complex(dt * _phi2(np.array([z]))[0])
    g0 = complex(dt * _phi1(np.array([z]))[0]) - g1
    p = -acc
    forcing = (g0 * p[:-1] + g1 * p[1:]).tolist()
    # Plain Python complex arithmetic: for a single period it is faster than
    # numpy's per-call overhead.
    hist = [0j] * acc.size
    w = 0j
    for k, f in enumerate(forcing):
        w = e_step * w + f
        hist[k + 1] = w
    return np.imag(np.array(hist, dtype=np.complex128)) / lam[0].imag
