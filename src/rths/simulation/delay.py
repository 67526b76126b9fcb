"""The delay between two histories of a run: the cross-correlation estimate.

Used on a run's command and measured displacement (the J1 delay of a study's
probes, :mod:`rths.batch.tasks`) and on a real test's records
(:mod:`rths.stats.measured`, which re-exports it); here, below both, so that
a study's tasks do not import the statistics layer.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import signal

from ..errors import RthsInputError


def xcorr_delay(command: Any, measured: Any, dt: float, max_delay_s: float) -> float:
    """Delay at the peak of the cross-correlation, with parabolic interpolation, s.

    The means are removed and the normalised cross-correlation
    ``rho(k) = sum_i m_i c_(i-k) / sqrt(sum_i c_(i-k)**2)`` is computed over a
    fixed window of ``m`` (all samples at least ``max_delay_s`` from either
    end), for lags ``|k| dt <= max_delay_s``. The fixed window matters: with
    the usual full cross-correlation the number of overlapping samples changes
    with the lag, which for smooth displacement histories shifts the peak by a
    sizeable fraction of a sample. A parabola through the peak and its two
    neighbours then gives the fractional lag.

    Parameters
    ----------
    command, measured : array_like
        Histories on the same uniform time grid.
    dt : float
        Time step, s.
    max_delay_s : float
        Largest delay magnitude considered, s.
    """
    c = np.asarray(command, float) - np.mean(command)
    m = np.asarray(measured, float) - np.mean(measured)
    K = max(1, int(math.floor(max_delay_s / dt)))
    if c.size <= 2 * K + 2:
        raise RthsInputError("record too short for the delay search range")
    mw = m[K : c.size - K]
    # valid-mode correlation: entry j is sum_i c[i + j] mw[i], i.e. lag k = K - j.
    raw = signal.correlate(c, mw, mode="valid", method="fft")
    nw = mw.size
    csq = np.concatenate([[0.0], np.cumsum(c * c)])
    energy = csq[np.arange(2 * K + 1) + nw] - csq[np.arange(2 * K + 1)]
    rho = raw / np.sqrt(np.maximum(energy, 1e-300))
    lags = K - np.arange(2 * K + 1)
    rho, lags = rho[::-1], lags[::-1]  # increasing lag
    i = int(np.argmax(rho))
    frac = 0.0
    if 0 < i < rho.size - 1:
        y0, y1, y2 = rho[i - 1], rho[i], rho[i + 1]
        den = y0 - 2 * y1 + y2
        if den < 0:
            frac = 0.5 * (y0 - y2) / den
    return float((lags[i] + frac) * dt)


__all__ = ["xcorr_delay"]
