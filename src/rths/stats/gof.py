"""Goodness of fit of a lognormal law (:func:`lognormal_gof`) and Q-Q plot data (:func:`qq_data`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy import stats as sps

from ..errors import RthsInputError
from .lognormal import _as_delays, fit_lognormal

__all__ = ["GOF_LEVEL", "lognormal_gof", "poor_fit", "qq_data"]

_GOF_MC_SAMPLES = 999

#: Level of the goodness-of-fit test: a p-value below it is a poor fit (the report's
#: tables say so, ``rths fit`` warns, the reproduction counts the groups that pass).
GOF_LEVEL = 0.05


def poor_fit(gof: Mapping[str, Any] | None, level: float = GOF_LEVEL) -> bool:
    """Whether a goodness-of-fit result rejects the lognormal law at ``level``.

    Parameters
    ----------
    gof : mapping or None
        A :func:`lognormal_gof` result (``{"pvalue": ...}``); None (no test, e.g. a
        censored group) is not a poor fit, only an untested one.
    level : float
        Level of the test (default :data:`GOF_LEVEL`).
    """
    if not gof or gof.get("pvalue") is None:
        return False
    p = float(gof["pvalue"])
    return math.isfinite(p) and p < level


def lognormal_gof(
    delays_s: Any,
    censored: Any | None = None,
    *,
    statistic: str = "ad",
    n_mc_samples: int = _GOF_MC_SAMPLES,
    rng: np.random.Generator | int | None = 0,
) -> dict[str, Any] | None:
    """Goodness of fit of the lognormal law (normal law of ``ln tau``).

    Uses :func:`scipy.stats.goodness_of_fit` on ``ln tau`` against the normal
    family with ``mu`` and ``sigma`` estimated (composite hypothesis), so the
    p-value comes from a parametric Monte-Carlo null distribution rather than
    the tables for a fully specified law. Caveat: the test assumes independent
    observations; the a/b components of a record are correlated, which makes
    the p-value somewhat optimistic (too small a spread in the null).

    Parameters
    ----------
    delays_s : array_like
        Critical delays, s.
    censored : array_like of bool, optional
        Right-censoring flags. If any observation is censored the test is not
        available and None is returned (the EDF statistics assume complete
        samples).
    statistic : {"ad", "ks", "cvm"}
        Anderson-Darling (default), Kolmogorov-Smirnov or Cramér-von Mises.
    n_mc_samples : int
        Monte-Carlo samples for the null distribution.
    rng : numpy.random.Generator or int or None
        Random generator or seed.

    Returns
    -------
    dict or None
        ``{"statistic", "pvalue", "test"}``, or None for censored groups.
    """
    tau, cens = _as_delays(delays_s, censored)
    if cens.any():
        return None
    names = {"ad": "Anderson-Darling", "ks": "Kolmogorov-Smirnov", "cvm": "Cramer-von Mises"}
    if statistic not in names:
        raise RthsInputError(f"unknown goodness-of-fit statistic {statistic!r}; use ad, ks, cvm")
    y = np.log(tau)
    if y.size < 3 or np.ptp(y) <= 0:
        return None
    res = sps.goodness_of_fit(
        sps.norm, y, statistic=statistic, n_mc_samples=n_mc_samples, rng=np.random.default_rng(rng)
    )
    return {
        "statistic": float(res.statistic),
        "pvalue": float(res.pvalue),
        "test": f"{names[statistic]} on ln(tau) vs normal, mu and sigma estimated "
        f"(scipy.stats.goodness_of_fit, {n_mc_samples} Monte-Carlo samples)",
    }


def qq_data(
    delays_s: Any,
    censored: Any | None = None,
    mu: float | None = None,
    sigma: float | None = None,
) -> dict[str, np.ndarray]:
    """Normal Q-Q plot data of ``ln tau`` (uncensored points only).

    Plotting positions: Hazen, ``p_i = (i - 0.5) / n`` for the i-th smallest
    of n. With right-censoring, ``p`` at each uncensored observation is the
    midpoint of the Kaplan-Meier step there, ``(F(t-) + F(t)) / 2`` with
    ``F = 1 - S_KM``; this reduces to Hazen when nothing is censored. Censored
    observations get no point (their value is only a lower bound) but move the
    positions of larger uncensored ones.

    Parameters
    ----------
    delays_s : array_like
        Critical delays, s.
    censored : array_like of bool, optional
        Right-censoring flags.
    mu, sigma : float, optional
        Fitted parameters; default: :func:`fit_lognormal` of the data.

    Returns
    -------
    dict
        ``plotting_position`` (p), ``theoretical_z`` (standard normal
        quantile of p), ``theoretical_ln`` (``mu + sigma * z``, ln s),
        ``sample_ln`` (sorted ``ln tau``, ln s), ``sample_s`` (sorted tau, s),
        and the ``mu``, ``sigma`` used.
    """
    tau, cens = _as_delays(delays_s, censored)
    if mu is None or sigma is None:
        mu, sigma = fit_lognormal(tau, cens)
    # Ties: uncensored before censored, the usual Kaplan-Meier convention.
    order = np.lexsort((cens, tau))
    t, c = tau[order], cens[order]
    n = t.size
    at_risk = n - np.arange(n)
    surv_after = np.cumprod(np.where(c, 1.0, 1.0 - 1.0 / at_risk))
    surv_before = np.concatenate([[1.0], surv_after[:-1]])
    p = 1.0 - 0.5 * (surv_before + surv_after)
    keep = ~c
    p = p[keep]
    z = sps.norm.ppf(p)
    return {
        "plotting_position": p,
        "theoretical_z": z,
        "theoretical_ln": mu + sigma * z,
        "sample_ln": np.log(t[keep]),
        "sample_s": t[keep],
        "mu": np.float64(mu),
        "sigma": np.float64(sigma),
    }
