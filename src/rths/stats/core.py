"""Lognormal laws of critical delays: fits, confidence intervals, goodness of fit.

The critical delay ``tau_c`` of a run is the actuator delay at which the MAX
error reaches the target (e.g. 10 %). Over a ground-motion suite the critical
delays follow a lognormal law, ``ln tau_c ~ N(mu, sigma**2)`` (Ryan, Chen &
Richardson, ICASP12 2015). This module

* fits ``mu`` and ``sigma`` by maximum likelihood, with right-censored runs
  (the error never reached the target within the searched delays) handled by
  censored maximum likelihood (:func:`fit_lognormal`);
* gives confidence intervals by a cluster bootstrap over ground-motion records,
  because the two horizontal components a/b of a FEMA P695 record are
  correlated (:func:`cluster_bootstrap`);
* tests goodness of fit (:func:`lognormal_gof`) and gives Q-Q plot data
  (:func:`qq_data`);
* fits groups of a ``results.parquet`` study table (:func:`fit_results`) and
  the regression of ``ln tau_c`` on ``ln`` (ductility demand)
  (:func:`fit_ductility_regression`);
* reads and writes the fits JSON document (:func:`write_fits`,
  :func:`read_fits`; format in :func:`fit_results`), a
  :class:`rths.stats.fits.FitsDocument`.

Delays are in seconds throughout; ``mu`` is the mean of ``ln(tau / 1 s)``.
Turning a fit into a probability of exceedance is :mod:`rths.stats.reliability`.
"""

from __future__ import annotations

import json
import math
import sys
import warnings
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import optimize, special
from scipy import stats as sps

from .. import __version__
from ..errors import RthsInputError
from .fits import (
    FITS_FORMAT,
    FITS_FORMAT_VERSION,
    DuctilityRegression,
    FitsDocument,
    GroupEntry,
    ductility_bin_range,
    group_sort_key,
)

__all__ = [
    "ESTIMATOR",
    "FITS_FORMAT",
    "BootstrapSummary",
    "FitsDocument",
    "GroupFit",
    "censored_normal_mle",
    "cluster_bootstrap",
    "cluster_keys",
    "ductility_bin_labels",
    "ductility_bin_range",
    "fit_ductility_regression",
    "fit_group",
    "fit_lognormal",
    "fit_results",
    "group_sort_key",
    "load_results",
    "lognormal_gof",
    "make_synthetic_results",
    "qq_data",
    "read_fits",
    "write_fits",
]

# FITS_FORMAT, FITS_FORMAT_VERSION (name and version of the fits JSON format),
# ductility_bin_range and group_sort_key live in rths.stats.fits, with the document;
# they are imported above and stay available here.

#: The estimator, as recorded in the fits JSON (top-level key ``estimator``).
ESTIMATOR = (
    "maximum likelihood of a lognormal law of critical_delay_s, i.e. a normal law of "
    "ln(critical_delay_s); right-censored rows (error never reached the target within "
    "the searched delays; critical_delay_s is the search bound) enter through the "
    "survival function (censored MLE, scipy.stats.CensoredData). Without censoring "
    "mu = mean(ln tau) and sigma = population standard deviation (ddof=0) of ln tau. "
    "Confidence intervals: cluster bootstrap resampling whole ground-motion records "
    "(both components together)."
)

#: Columns of results.parquet that fitting needs (besides ``record``/``record_id``).
REQUIRED_COLUMNS = ("critical_delay_s", "censored", "target_pct")

_DEFAULT_CONFIDENCE = 0.95
_DEFAULT_RESAMPLES = 2000
_GOF_MC_SAMPLES = 999
_MIN_CLUSTERS_FOR_CI = 3


# --------------------------------------------------------------------------- #
# Point estimates
# --------------------------------------------------------------------------- #
def _tight_fmin(func: Callable, x0: np.ndarray, args: tuple = (), disp: int = 0) -> np.ndarray:
    """Nelder-Mead with tight tolerances for scipy's ``fit(..., optimizer=)``.

    scipy's default (xtol=1e-4) leaves censored fits off by ~1e-5 in ln space,
    which would make the normal-on-ln and lognormal fits disagree visibly; these
    tolerances agree with the exact (Newton) maximum to ~1e-8 at a few times the
    cost. (Much tighter ftol makes Nelder-Mead run to maxfun for large samples.)
    """
    return optimize.fmin(func, x0, args=args, disp=disp, xtol=1e-10, ftol=1e-10, maxfun=5000)


def _as_delays(delays_s: Any, censored: Any | None) -> tuple[np.ndarray, np.ndarray]:
    tau = np.asarray(delays_s, dtype=float).ravel()
    cens = (
        np.zeros(tau.shape, dtype=bool)
        if censored is None
        else np.asarray(censored, dtype=bool).ravel()
    )
    if cens.shape != tau.shape:
        raise RthsInputError(
            f"censored flags ({cens.size}) and delays ({tau.size}) differ in length"
        )
    if tau.size == 0:
        raise RthsInputError("no critical delays to fit")
    if not np.all(np.isfinite(tau)) or np.any(tau <= 0):
        raise RthsInputError("critical delays must be finite and > 0 s")
    return tau, cens


def fit_lognormal(delays_s: Any, censored: Any | None = None) -> tuple[float, float]:
    """Maximum-likelihood lognormal fit of critical delays.

    Fits a normal law to ``ln(delays_s)`` with :func:`scipy.stats.norm.fit`.
    Without censoring this is the closed form: ``mu`` = mean of ``ln tau`` and
    ``sigma`` = *population* standard deviation (``ddof=0``) of ``ln tau``.
    With right-censored observations the likelihood is
    ``prod_uncensored pdf(ln tau_i) * prod_censored sf(ln c_j)`` (data passed as
    :class:`scipy.stats.CensoredData`), maximised numerically with tight
    tolerances. This equals ``scipy.stats.lognorm.fit(..., floc=0)`` with
    ``mu = ln(scale)`` and ``sigma = s``; the normal-on-ln form is used because
    it is better conditioned.

    Parameters
    ----------
    delays_s : array_like
        Critical delays, s (> 0). For censored entries, the censoring bound
        (the largest delay searched), s.
    censored : array_like of bool, optional
        True where the observation is right-censored (``tau_c > delays_s``).

    Returns
    -------
    mu : float
        Mean of ``ln(tau_c / 1 s)``.
    sigma : float
        Standard deviation of ``ln tau_c`` (dimensionless).

    Raises
    ------
    RthsInputError
        If fewer than two uncensored delays, or they do not differ.
    """
    tau, cens = _as_delays(delays_s, censored)
    y = np.log(tau)
    yu = y[~cens]
    if yu.size < 2 or np.ptp(yu) <= 0:
        raise RthsInputError(
            f"cannot fit a lognormal law: need at least two different uncensored critical "
            f"delays, got {yu.size} uncensored of {y.size}"
        )
    if not cens.any():
        mu, sigma = sps.norm.fit(yu)
    else:
        data = sps.CensoredData(uncensored=yu, right=y[cens])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            mu, sigma = sps.norm.fit(data, optimizer=_tight_fmin)
    if not (np.isfinite(mu) and np.isfinite(sigma) and sigma > 0):
        raise RthsInputError("the lognormal fit did not converge (degenerate data?)")
    return float(mu), float(sigma)


def censored_normal_mle(
    y: Any,
    censored: Any | None = None,
    X: Any | None = None,
    weights: Any | None = None,
    *,
    max_iter: int = 200,
    tol: float = 1e-11,
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted right-censored normal regression (Tobit) by Newton's method, vectorised.

    Model: ``y_i = x_i . beta + sigma * eps_i``, ``eps ~ N(0, 1)``; a censored
    ``y_i`` means the true value is larger than ``y_i``. The log-likelihood is
    maximised in Olsen's parametrisation ``theta = beta / sigma``, ``h = 1 /
    sigma``, where it is globally concave, so Newton's method with step
    halving converges to the unique maximum. Many weight vectors are solved at
    once, which is what makes the cluster bootstrap of censored fits fast
    (a bootstrap resample is a vector of multiplicities). With ``X`` a column
    of ones this is the censored lognormal fit of :func:`fit_lognormal` (on
    ``y = ln tau``), to which it agrees to ~1e-9.

    Parameters
    ----------
    y : array_like, shape (n,)
        Observations (here ``ln`` of delays in s).
    censored : array_like of bool, shape (n,), optional
        Right-censoring flags.
    X : array_like, shape (n, p), optional
        Design matrix; default a column of ones (plain normal fit).
    weights : array_like, shape (n,) or (B, n), optional
        Non-negative observation weights (multiplicities), one row per fit.
    max_iter : int
        Maximum Newton iterations.
    tol : float
        Convergence tolerance on the Newton step.

    Returns
    -------
    beta : ndarray, shape (p,) or (B, p)
        Coefficients; NaN where the maximum does not exist (e.g. no uncensored
        observation has weight).
    sigma : ndarray, shape () or (B,)
        Residual standard deviation (MLE, i.e. ddof=0 when nothing is censored).
    """
    y = np.asarray(y, dtype=float).ravel()
    n = y.size
    c = np.zeros(n, dtype=bool) if censored is None else np.asarray(censored, bool).ravel()
    X = np.ones((n, 1)) if X is None else np.asarray(X, dtype=float).reshape(n, -1)
    single = weights is None or np.ndim(weights) == 1
    W = np.ones((1, n)) if weights is None else np.atleast_2d(np.asarray(weights, float))
    p = X.shape[1]
    a = W * (~c)  # weights of uncensored observations
    b = W * c  # weights of censored observations

    # Start from weighted least squares on all observations (censored ones taken at
    # their bound); this is inside the concave region's basin like any other point.
    XtWX = np.einsum("bn,ni,nj->bij", W, X, X) + 1e-12 * np.eye(p)
    XtWy = np.einsum("bn,ni,n->bi", W, X, y)
    beta0 = np.linalg.solve(XtWX, XtWy[..., None])[..., 0]
    r0 = y[None, :] - beta0 @ X.T
    wsum = np.maximum(W.sum(axis=1), 1e-300)
    s0 = np.sqrt((W * r0**2).sum(axis=1) / wsum)
    s0 = np.maximum(s0, 1e-3 * (np.std(y) + 1e-12))
    q = np.concatenate([beta0 / s0[:, None], (1.0 / s0)[:, None]], axis=1)  # (B, p+1)

    def loglik(q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        theta, h = q[:, :p], q[:, p]
        with np.errstate(divide="ignore", invalid="ignore"):
            z = theta @ X.T - h[:, None] * y[None, :]
            lu = np.log(h)[:, None] - 0.5 * z**2
            lc = special.log_ndtr(z)
            return (np.where(a > 0, a * lu, 0.0) + np.where(b > 0, b * lc, 0.0)).sum(axis=1)

    ll = loglik(q, a, b)
    # Without uncensored weight the maximum does not exist (mu -> +inf): skip.
    n_unc = a.sum(axis=1)
    active = n_unc > 0
    for _ in range(max_iter):
        if not active.any():
            break
        qa = q[active]
        aa, ba = a[active], b[active]
        theta, h = qa[:, :p], qa[:, p]
        z = theta @ X.T - h[:, None] * y[None, :]
        lam = np.exp(sps.norm.logpdf(z) - special.log_ndtr(z))  # inverse Mills ratio
        g = -lam * (z + lam)  # d(lam)/dz, in (-1, 0)
        grad = np.empty_like(qa)
        grad[:, :p] = (aa * (-z) + ba * lam) @ X
        grad[:, p] = (aa * (1.0 / h[:, None] + z * y)).sum(1) - (ba * lam * y).sum(1)
        H = np.empty((qa.shape[0], p + 1, p + 1))
        H[:, :p, :p] = np.einsum("bn,ni,nj->bij", -aa + ba * g, X, X)
        H[:, :p, p] = ((aa - ba * g) * y) @ X
        H[:, p, :p] = H[:, :p, p]
        H[:, p, p] = (aa * (-1.0 / h[:, None] ** 2 - y**2)).sum(1) + (ba * g * y**2).sum(1)
        with np.errstate(all="ignore"):
            try:
                step = -np.linalg.solve(H, grad[..., None])[..., 0]
            except np.linalg.LinAlgError:
                step = np.full_like(qa, np.nan)
        bad = ~np.all(np.isfinite(step), axis=1)
        step[bad] = 0.0
        # Step halving keeps h > 0 and the likelihood from decreasing.
        t = np.ones(qa.shape[0])
        lla = ll[active]
        new = qa + step
        accepted = np.zeros(qa.shape[0], dtype=bool)
        for _ in range(60):
            llnew = np.nan_to_num(loglik(new, aa, ba), nan=-np.inf)
            llnew = np.where(new[:, p] > 0, llnew, -np.inf)
            accepted |= llnew >= lla - 1e-12 * (1 + np.abs(lla))
            if accepted.all():
                break
            t = np.where(accepted, t, t / 2)
            new = np.where(accepted[:, None], new, qa + t[:, None] * step)
        new = np.where(accepted[:, None], new, qa)
        llnew = loglik(new, aa, ba)
        idx = np.flatnonzero(active)
        q[idx] = new
        ll[idx] = llnew
        done = (
            bad
            | ~accepted
            | (np.max(np.abs(t[:, None] * step), axis=1) <= tol * (1 + np.max(np.abs(qa), axis=1)))
        )
        active[idx[done]] = False

    theta, h = q[:, :p], q[:, p]
    sigma = 1.0 / h
    beta = theta * sigma[:, None]
    # The maximum does not exist without uncensored weight (mu -> +inf), and an
    # exploding h means sigma -> 0 (all uncensored equal, censoring below them).
    scale = np.std(y) + 1e-12
    degenerate = (n_unc <= 0) | ~np.isfinite(ll) | (sigma < 1e-9 * scale)
    beta[degenerate] = np.nan
    sigma = np.where(degenerate, np.nan, sigma)
    if single:
        return beta[0], sigma[0]
    return beta, sigma


# --------------------------------------------------------------------------- #
# Bootstrap
# --------------------------------------------------------------------------- #
@dataclass
class BootstrapSummary:
    """Cluster-bootstrap confidence intervals of ``(mu, sigma)``.

    Attributes
    ----------
    mu, sigma, median_s : tuple of float
        ``(low, high)`` bounds; ``median_s = exp(mu)`` in s (its bounds are
        ``exp`` of the ``mu`` bounds: percentile and BCa intervals respect
        monotone transformations).
    confidence_level : float
        Two-sided confidence level, e.g. 0.95.
    method : str
        ``"BCa"`` or ``"percentile"`` (``"percentile"`` also when BCa had to
        fall back because some resamples had no fit).
    n_resamples, n_clusters, n_degenerate : int
        Resamples drawn, clusters (records) resampled, resamples without a
        maximum-likelihood estimate (all censored), which are dropped.
    replicates_mu, replicates_sigma : ndarray
        The bootstrap distribution (finite replicates only).
    se_mu, se_sigma : float
        Bootstrap standard errors.
    """

    mu: tuple[float, float]
    sigma: tuple[float, float]
    median_s: tuple[float, float]
    confidence_level: float
    method: str
    n_resamples: int
    n_clusters: int
    n_degenerate: int
    replicates_mu: np.ndarray = field(repr=False)
    replicates_sigma: np.ndarray = field(repr=False)
    se_mu: float = math.nan
    se_sigma: float = math.nan


def _cluster_codes(clusters: Any, n: int) -> tuple[np.ndarray, int]:
    if clusters is None:
        return np.arange(n), n
    keys = np.asarray(clusters).ravel()
    if keys.size != n:
        raise RthsInputError(f"cluster keys ({keys.size}) and delays ({n}) differ in length")
    codes, uniques = pd.factorize(pd.Series(keys, dtype=object), sort=True)
    return codes.astype(np.intp), len(uniques)


def _counts(idx: np.ndarray, n_clusters: int) -> np.ndarray:
    """Multiplicity of each cluster in each resample (rows of ``idx``)."""
    flat = idx.reshape(-1, idx.shape[-1]).astype(np.intp)
    offs = flat + n_clusters * np.arange(flat.shape[0])[:, None]
    return np.bincount(offs.ravel(), minlength=flat.shape[0] * n_clusters).reshape(
        flat.shape[0], n_clusters
    )


def _bootstrap_cis(
    statistic: Callable,
    n_clusters: int,
    *,
    confidence_level: float,
    n_resamples: int,
    method: str,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, str, int, np.ndarray]:
    """Run scipy.stats.bootstrap over cluster indices; handle degenerate resamples.

    Returns ``(low, high, method_used, n_degenerate, replicates)`` where the
    replicates have shape (k, n_finite).
    """
    idx = np.arange(n_clusters)
    with warnings.catch_warnings():
        # Degenerate resamples (NaN statistics) are handled below.
        warnings.simplefilter("ignore")
        res = sps.bootstrap(
            (idx,),
            statistic,
            n_resamples=n_resamples,
            vectorized=True,
            confidence_level=confidence_level,
            method=method,
            batch=500,
            rng=rng,
        )
    dist = np.atleast_2d(res.bootstrap_distribution)
    finite = np.all(np.isfinite(dist), axis=0)
    n_degenerate = int((~finite).sum())
    lo = np.atleast_1d(np.asarray(res.confidence_interval.low, dtype=float))
    hi = np.atleast_1d(np.asarray(res.confidence_interval.high, dtype=float))
    used = "BCa" if method.lower() == "bca" else method
    if n_degenerate or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
        # Some resamples had every record censored (no MLE): scipy's interval is
        # NaN then. Fall back to the percentile interval of the finite replicates
        # (a mild optimism, reported through n_degenerate).
        used = "percentile"
        if finite.sum() < 0.9 * dist.shape[1]:
            lo = np.full(dist.shape[0], np.nan)
            hi = np.full(dist.shape[0], np.nan)
        else:
            alpha = (1 - confidence_level) / 2
            lo = np.quantile(dist[:, finite], alpha, axis=1)
            hi = np.quantile(dist[:, finite], 1 - alpha, axis=1)
    return lo, hi, used, n_degenerate, dist[:, finite]


def cluster_bootstrap(
    delays_s: Any,
    censored: Any | None = None,
    clusters: Any | None = None,
    *,
    confidence_level: float = _DEFAULT_CONFIDENCE,
    n_resamples: int = _DEFAULT_RESAMPLES,
    method: str = "BCa",
    rng: np.random.Generator | int | None = 0,
) -> BootstrapSummary:
    """Cluster-bootstrap confidence intervals of the lognormal ``(mu, sigma)``.

    Whole clusters (ground-motion records: both components a/b, and every
    other configuration run with that record) are resampled with replacement,
    because observations within a record are correlated; resampling single
    rows would understate the uncertainty. This is done with
    :func:`scipy.stats.bootstrap` applied to the vector of cluster indices
    ``0..K-1`` with a statistic that turns a resample of cluster indices into
    observation multiplicities and refits by maximum likelihood (closed form
    without censoring, :func:`censored_normal_mle` with it). BCa's jackknife
    therefore leaves out one whole record at a time.

    Parameters
    ----------
    delays_s : array_like
        Critical delays (censoring bounds for censored rows), s.
    censored : array_like of bool, optional
        Right-censoring flags.
    clusters : array_like, optional
        Cluster key of each observation (e.g. the record number); default:
        every observation is its own cluster (ordinary bootstrap).
    confidence_level : float
        Two-sided confidence level.
    n_resamples : int
        Bootstrap resamples.
    method : {"BCa", "percentile"}
        scipy's interval method.
    rng : numpy.random.Generator or int or None
        Random generator or seed (seeded by default for reproducible fits).

    Returns
    -------
    BootstrapSummary

    Raises
    ------
    RthsInputError
        If there are fewer than three clusters.
    """
    tau, cens = _as_delays(delays_s, censored)
    y = np.log(tau)
    codes, K = _cluster_codes(clusters, y.size)
    if K < _MIN_CLUSTERS_FOR_CI:
        raise RthsInputError(f"bootstrap needs at least {_MIN_CLUSTERS_FOR_CI} records, got {K}")
    if not 0 < confidence_level < 1:
        raise RthsInputError(f"confidence level must be in (0, 1), got {confidence_level}")
    any_cens = bool(cens.any())

    def statistic(i: np.ndarray, axis: int = -1) -> np.ndarray:
        i = np.moveaxis(np.asarray(i), axis, -1)
        lead = i.shape[:-1]
        W = _counts(i, K)[:, codes].astype(float)  # (batch, n) multiplicities
        if any_cens:
            beta, sig = censored_normal_mle(y, cens, weights=W)
            mu = beta[:, 0]
        else:
            ws = W.sum(axis=1)
            mu = (W @ y) / ws
            sig = np.sqrt((W * (y[None, :] - mu[:, None]) ** 2).sum(axis=1) / ws)
            sig = np.where(sig > 0, sig, np.nan)
        return np.stack([mu.reshape(lead), sig.reshape(lead)])

    gen = np.random.default_rng(rng)
    lo, hi, used, n_deg, reps = _bootstrap_cis(
        statistic,
        K,
        confidence_level=confidence_level,
        n_resamples=n_resamples,
        method=method,
        rng=gen,
    )
    se = np.std(reps, axis=1, ddof=1) if reps.shape[1] > 1 else np.full(2, np.nan)
    return BootstrapSummary(
        mu=(float(lo[0]), float(hi[0])),
        sigma=(float(lo[1]), float(hi[1])),
        median_s=(float(np.exp(lo[0])), float(np.exp(hi[0]))),
        confidence_level=float(confidence_level),
        method=used,
        n_resamples=int(n_resamples),
        n_clusters=int(K),
        n_degenerate=n_deg,
        replicates_mu=reps[0],
        replicates_sigma=reps[1],
        se_mu=float(se[0]),
        se_sigma=float(se[1]),
    )


# --------------------------------------------------------------------------- #
# Goodness of fit and Q-Q data
# --------------------------------------------------------------------------- #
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


# --------------------------------------------------------------------------- #
# Results tables
# --------------------------------------------------------------------------- #
def cluster_keys(df: pd.DataFrame) -> pd.Series:
    """Cluster (ground-motion record) key of each row of a results table.

    The components of one record are correlated, so a bootstrap resamples
    records, not rows. A row's key is:

    * ``"rsn:<n>"`` when the table has an ``rsn`` column and the row's RSN
      (PEER record sequence number) is not null. The RSN names the record
      whatever it was loaded from, so the two components of a record read
      from two files (``RSN953_NORTHR_MUL009.AT2`` and ``..._MUL279.AT2``)
      are one cluster, as are a built-in record and the same record from a
      file. The two components of a built-in record share their RSN, so for
      them this gives the clusters of the record number.
    * otherwise the record number (column ``record``), prefixed with the
      first part of ``record_id`` (the record set, ``"farfield/2/a"`` ->
      ``"farfield/2"``) when that column is present, so that record 2 of two
      different sets are different clusters; the component is never part of
      the key. For motion files without an RSN, ``record`` is the file's
      position, so every such file is its own cluster.
    * without a ``record`` column, ``record_id`` without its last part.

    Parameters
    ----------
    df : DataFrame
        Results rows (:func:`load_results`).

    Returns
    -------
    Series of str
        One key per row, aligned with ``df``.

    Raises
    ------
    RthsInputError
        Neither a ``record`` nor a ``record_id`` column.
    """
    if "record" in df.columns:
        rec = df["record"].astype(str)
        if "record_id" in df.columns:
            prefix = df["record_id"].astype(str).str.split("/", n=1).str[0]
            keys = prefix + "/" + rec
        else:
            keys = rec
    elif "record_id" in df.columns:
        # Without a record number, drop the trailing component from record_id.
        keys = df["record_id"].astype(str).str.rsplit("/", n=1).str[0]
    else:
        raise RthsInputError("results have neither a 'record' nor a 'record_id' column")
    if "rsn" in df.columns:
        # A column with nulls reads back from parquet as float (960.0): print
        # the integer. The "rsn:" prefix keeps these keys apart from the
        # fallback ones ("farfield/2", or bare record numbers).
        rsn = pd.to_numeric(df["rsn"], errors="coerce")
        known = rsn.notna()
        if known.any():
            keys = keys.copy()
            keys[known] = "rsn:" + rsn[known].astype("int64").astype(str)
    return keys


def load_results(path: str | Path) -> tuple[pd.DataFrame, dict[str, int]]:
    """Read a study's ``results.parquet`` and keep the rows usable for fits.

    Parameters
    ----------
    path : str or Path
        The parquet file, or the study directory that contains
        ``results.parquet``.

    Returns
    -------
    rows : DataFrame
        Rows with ``status == "ok"`` and a finite critical delay > 0 s.
    excluded : dict
        ``{"status_not_ok": n, "no_critical_delay": m}``: rows left out.

    Raises
    ------
    RthsInputError
        Missing file, unreadable file, missing columns, or no usable row.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "results.parquet"
    if not p.is_file():
        raise RthsInputError(f"results file not found: {p}")
    try:
        df = pd.read_parquet(p)
    except Exception as exc:  # pyarrow raises several unrelated types
        raise RthsInputError(f"cannot read {p} as parquet: {exc}") from None
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise RthsInputError(
            f"{p}: missing column(s) {', '.join(missing)} (a results table with critical "
            f"delays is needed; columns present: {', '.join(map(str, df.columns))})"
        )
    rows, excluded = select_usable_rows(df)
    if rows.empty:
        raise RthsInputError(
            f"{p}: no usable critical delays ({len(df)} rows; excluded: "
            + ", ".join(f"{k}={v}" for k, v in excluded.items())
            + ")"
        )
    cluster_keys(rows)  # fail early without record columns
    return rows, excluded


def select_usable_rows(df: pd.DataFrame) -> tuple[pd.DataFrame, dict[str, int]]:
    """Rows with status "ok" and a finite critical delay > 0 s, plus exclusion counts."""
    if "status" in df.columns:
        ok = df["status"].astype(str).eq("ok").to_numpy()
    else:
        ok = np.ones(len(df), dtype=bool)
    tau = pd.to_numeric(df["critical_delay_s"], errors="coerce").to_numpy(dtype=float)
    good = np.isfinite(tau) & (tau > 0)
    excluded = {
        "status_not_ok": int((~ok).sum()),
        "no_critical_delay": int((ok & ~good).sum()),
    }
    rows = df.loc[ok & good].copy()
    rows["critical_delay_s"] = tau[ok & good]
    rows["censored"] = rows["censored"].fillna(False).astype(bool)
    return rows, excluded


def ductility_bin_labels(ductility: Any, edges: Sequence[float]) -> pd.Series:
    """Label each ductility demand with its bin.

    Edges ``e0 < e1 < ... < ek`` make bins ``"<e0"``, ``"[e0, e1)"``, ...,
    ``">=ek"`` (the open-ended ones only appear if populated); a missing or
    non-positive ductility gets no label (NaN).

    Parameters
    ----------
    ductility : array_like
        Ductility demands (peak displacement / yield displacement, -).
    edges : sequence of float
        Increasing bin edges (-).
    """
    e = np.asarray(list(edges), dtype=float)
    if e.size == 0 or not np.all(np.isfinite(e)) or np.any(np.diff(e) <= 0) or e[0] <= 0:
        raise RthsInputError(f"ductility bins must be increasing and > 0, got {list(edges)}")
    d = pd.to_numeric(pd.Series(ductility), errors="coerce").to_numpy(dtype=float)
    labels = [f"<{_g(e[0])}"]
    labels += [f"[{_g(lo)}, {_g(hi)})" for lo, hi in zip(e[:-1], e[1:], strict=True)]
    labels.append(f">={_g(e[-1])}")
    k = np.searchsorted(e, d, side="right")
    out = np.array(labels, dtype=object)[np.clip(k, 0, len(labels) - 1)]
    out[~(np.isfinite(d) & (d > 0))] = None
    index = ductility.index if isinstance(ductility, pd.Series) else None
    return pd.Series(out, index=index, dtype=object)


def _g(x: float) -> str:
    return f"{x:g}"


# --------------------------------------------------------------------------- #
# Group fits
# --------------------------------------------------------------------------- #
@dataclass
class GroupFit:
    """Lognormal fit of the critical delays of one group of runs.

    The fit as computed (with the full bootstrap result); the fits document
    stores it as a :class:`rths.stats.fits.GroupEntry` (:meth:`to_dict`).

    Attributes
    ----------
    group : dict
        Column -> value defining the group (empty for all rows).
    n, n_censored, n_clusters : int
        Observations, right-censored ones, ground-motion records.
    mu, sigma : float
        MLE of the mean and standard deviation of ``ln tau_c`` (tau in s).
    target_pct : float
        The MAX-error target these critical delays refer to, %.
    boot : BootstrapSummary or None
        Cluster-bootstrap intervals (None if too few records).
    gof : dict or None
        :func:`lognormal_gof` result (None for censored groups).
    note : str or None
        Why intervals or GoF are missing, if they are.
    """

    group: dict[str, Any]
    n: int
    n_censored: int
    n_clusters: int
    mu: float
    sigma: float
    target_pct: float
    boot: BootstrapSummary | None = None
    gof: dict[str, Any] | None = None
    note: str | None = None

    @property
    def median_s(self) -> float:
        """Median critical delay ``exp(mu)``, s."""
        return math.exp(self.mu)

    def to_dict(self, *, replicates: bool = True) -> dict[str, Any]:
        """The group's entry of the fits JSON (see :func:`fit_results`)."""
        d: dict[str, Any] = {
            "group": dict(self.group),
            "n": self.n,
            "n_censored": self.n_censored,
            "n_clusters": self.n_clusters,
            "mu": self.mu,
            "sigma": self.sigma,
            "median_s": self.median_s,
            "target_pct": self.target_pct,
        }
        if "ductility_bin" in self.group and self.group["ductility_bin"] is not None:
            d["ductility_bin_range"] = ductility_bin_range(str(self.group["ductility_bin"]))
        if self.boot is not None:
            b = self.boot
            d["ci"] = {
                "mu": list(b.mu),
                "sigma": list(b.sigma),
                "median_s": list(b.median_s),
                "confidence_level": b.confidence_level,
                "method": b.method,
                "n_resamples": b.n_resamples,
                "n_degenerate": b.n_degenerate,
            }
            d["se"] = {"mu": b.se_mu, "sigma": b.se_sigma}
            if replicates:
                d["replicates"] = {
                    "mu": _round_list(b.replicates_mu),
                    "sigma": _round_list(b.replicates_sigma),
                }
        else:
            d["ci"] = None
        d["gof"] = self.gof
        if self.note:
            d["note"] = self.note
        return d


def _round_list(x: np.ndarray, digits: int = 7) -> list[float]:
    # 7 significant digits keep the file small and are far below bootstrap noise.
    return [float(f"{v:.{digits}g}") for v in np.asarray(x, dtype=float)]


def fit_group(
    rows: pd.DataFrame,
    group: dict[str, Any] | None = None,
    *,
    confidence_level: float = _DEFAULT_CONFIDENCE,
    n_resamples: int = _DEFAULT_RESAMPLES,
    method: str = "BCa",
    gof_statistic: str = "ad",
    rng: np.random.Generator | int | None = 0,
) -> GroupFit:
    """Fit the lognormal law, its bootstrap intervals and GoF for one group of rows.

    Parameters
    ----------
    rows : DataFrame
        Usable rows (see :func:`load_results`) of a single target.
    group : dict, optional
        The group's defining column values (stored as is).
    confidence_level, n_resamples, method
        See :func:`cluster_bootstrap`.
    gof_statistic : str
        See :func:`lognormal_gof`.
    rng : numpy.random.Generator or int or None
        Random generator or seed.

    Returns
    -------
    GroupFit
    """
    gen = np.random.default_rng(rng)
    tau = rows["critical_delay_s"].to_numpy(dtype=float)
    cens = rows["censored"].to_numpy(dtype=bool)
    keys = cluster_keys(rows).to_numpy()
    targets = pd.unique(rows["target_pct"])
    if len(targets) != 1:
        raise RthsInputError(f"a group must have a single target_pct, got {list(targets)}")
    mu, sigma = fit_lognormal(tau, cens)
    K = len(pd.unique(keys))
    fit = GroupFit(
        group=dict(group or {}),
        n=int(tau.size),
        n_censored=int(cens.sum()),
        n_clusters=int(K),
        mu=mu,
        sigma=sigma,
        target_pct=float(targets[0]),
    )
    if K >= _MIN_CLUSTERS_FOR_CI:
        fit.boot = cluster_bootstrap(
            tau,
            cens,
            keys,
            confidence_level=confidence_level,
            n_resamples=n_resamples,
            method=method,
            rng=gen,
        )
    else:
        fit.note = f"no confidence interval: {K} record(s), need {_MIN_CLUSTERS_FOR_CI}"
    fit.gof = lognormal_gof(tau, cens, statistic=gof_statistic, rng=gen)
    if fit.gof is None and cens.any():
        fit.note = (fit.note + "; " if fit.note else "") + (
            "goodness of fit not available for censored groups"
        )
    return fit


# --------------------------------------------------------------------------- #
# Ductility regression
# --------------------------------------------------------------------------- #
_SIGMA_MODELS = ("constant", "abs-residual")


def fit_ductility_regression(
    rows: pd.DataFrame,
    *,
    with_frequency: bool = False,
    sigma_model: str = "constant",
    confidence_level: float = _DEFAULT_CONFIDENCE,
    n_resamples: int = _DEFAULT_RESAMPLES,
    method: str = "BCa",
    rng: np.random.Generator | int | None = 0,
    replicates: bool = True,
) -> dict[str, Any]:
    """Regression of ``ln tau_c`` on ``ln`` ductility demand (optionally ``ln`` frequency).

    Model: ``ln tau_c = b0 + b1 ln(ductility) [+ b2 ln(natural_frequency)] + sigma eps``
    with ``eps ~ N(0, 1)``, fitted by maximum likelihood with right-censored rows
    (Tobit; ordinary least squares when nothing is censored, with the MLE
    ``sigma`` = RMS residual, ddof=0). Then ``mu(D) = b0 + b1 ln D [+ b2 ln f]``.

    ``sigma(D)``:

    * ``"constant"`` (default): the residual ``sigma`` for every ductility;
    * ``"abs-residual"``: ``sigma(D) = sqrt(pi/2) (a0 + a1 ln D)``, from a
      least-squares fit of ``|residual|`` on ``ln D`` over *uncensored* rows
      (``E|r| = sigma sqrt(2/pi)`` for a normal residual). Censored residuals
      are only lower bounds and are left out, which biases ``sigma`` low where
      censoring is common.

    The regression uses every row given (all groups pooled) and the ductility
    demand of the exact run (column ``ductility``); rows without a positive
    ductility are left out.

    Parameters
    ----------
    rows : DataFrame
        Usable rows of a single target.
    with_frequency : bool
        Add ``ln(natural_frequency / 1 Hz)`` as a covariate.
    sigma_model : {"constant", "abs-residual"}
        How sigma depends on ductility.
    confidence_level, n_resamples, method, rng
        Cluster bootstrap over records, as in :func:`cluster_bootstrap`.
    replicates : bool
        Store the bootstrap replicates (used for assessment bounds).

    Returns
    -------
    dict
        The ``ductility_regression`` block of the fits JSON (see
        :func:`fit_results`).
    """
    if sigma_model not in _SIGMA_MODELS:
        raise RthsInputError(f"sigma model must be one of {_SIGMA_MODELS}, got {sigma_model!r}")
    if "ductility" not in rows.columns:
        raise RthsInputError("results have no 'ductility' column for the ductility regression")
    d = pd.to_numeric(rows["ductility"], errors="coerce").to_numpy(dtype=float)
    use = np.isfinite(d) & (d > 0)
    names = ["intercept", "ln_ductility"]
    if with_frequency:
        if "natural_frequency" not in rows.columns:
            raise RthsInputError("results have no 'natural_frequency' column")
        f = pd.to_numeric(rows["natural_frequency"], errors="coerce").to_numpy(dtype=float)
        use &= np.isfinite(f) & (f > 0)
        names.append("ln_natural_frequency")
    r = rows.loc[use]
    y = np.log(r["critical_delay_s"].to_numpy(dtype=float))
    cens = r["censored"].to_numpy(dtype=bool)
    lnd = np.log(d[use])
    cols = [np.ones_like(y), lnd]
    if with_frequency:
        lnf = np.log(f[use])
        cols.append(lnf)
    X = np.column_stack(cols)
    p = X.shape[1]
    if (~cens).sum() < p + 2 or np.ptp(lnd) <= 0 or (with_frequency and np.ptp(lnf) <= 0):
        raise RthsInputError(
            "too little data for the ductility regression (need varying ductility"
            + (" and frequency" if with_frequency else "")
            + f" and > {p + 1} uncensored rows)"
        )
    codes, K = _cluster_codes(cluster_keys(r).to_numpy(), y.size)
    Xs = np.column_stack([np.ones_like(y), lnd])
    unc = ~cens

    def solve(W: np.ndarray) -> np.ndarray:
        beta, sig = censored_normal_mle(y, cens, X, weights=W)
        out = [beta, sig[:, None]]
        if sigma_model == "abs-residual":
            res = np.abs(y[None, :] - beta @ X.T)
            Wu = W * unc
            A = np.einsum("bn,ni,nj->bij", Wu, Xs, Xs)
            rhs = np.einsum("bn,ni,bn->bi", Wu, Xs, np.nan_to_num(res))
            with np.errstate(all="ignore"):
                try:
                    a = np.linalg.solve(A, rhs[..., None])[..., 0]
                except np.linalg.LinAlgError:
                    a = np.full((W.shape[0], 2), np.nan)
            a = np.where(np.isfinite(beta[:, :1]), a, np.nan)
            out.append(a * math.sqrt(math.pi / 2))
        return np.concatenate(out, axis=1)

    est = solve(np.ones((1, y.size)))[0]
    if not np.all(np.isfinite(est)):
        raise RthsInputError("the ductility regression did not converge (degenerate data?)")
    beta, sig = est[:p], float(est[p])
    block: dict[str, Any] = {
        "model": "ln(critical_delay_s) = "
        + " + ".join(["b0"] + [f"b{k} {nm}" for k, nm in enumerate(names[1:], 1)])
        + " + sigma eps; right-censored (Tobit) maximum likelihood",
        "covariates": names[1:],
        "coefficients": dict(zip(names, map(float, beta), strict=True)),
        "sigma": sig,
        "sigma_model": sigma_model,
        "sigma_coefficients": None,
        "n": int(y.size),
        "n_censored": int(cens.sum()),
        "n_clusters": int(K),
        "target_pct": float(pd.unique(r["target_pct"])[0]),
        "ductility_range": [float(d[use].min()), float(d[use].max())],
    }
    if with_frequency:
        block["natural_frequency_range"] = [float(f[use].min()), float(f[use].max())]
    if sigma_model == "abs-residual":
        block["sigma_coefficients"] = {
            "intercept": float(est[p + 1]),
            "ln_ductility": float(est[p + 2]),
        }
        block["sigma_formula"] = "sigma(D) = c0 + c1 ln(D) (already scaled by sqrt(pi/2))"
    if K >= _MIN_CLUSTERS_FOR_CI:

        def statistic(i: np.ndarray, axis: int = -1) -> np.ndarray:
            i = np.moveaxis(np.asarray(i), axis, -1)
            lead = i.shape[:-1]
            W = _counts(i, K)[:, codes].astype(float)
            out = solve(W)
            return np.moveaxis(out, -1, 0).reshape((out.shape[1],) + lead)

        lo, hi, used, n_deg, reps = _bootstrap_cis(
            statistic,
            K,
            confidence_level=confidence_level,
            n_resamples=n_resamples,
            method=method,
            rng=np.random.default_rng(rng),
        )
        ci: dict[str, Any] = {
            "coefficients": {nm: [float(lo[k]), float(hi[k])] for k, nm in enumerate(names)},
            "sigma": [float(lo[p]), float(hi[p])],
            "confidence_level": float(confidence_level),
            "method": used,
            "n_resamples": int(n_resamples),
            "n_degenerate": n_deg,
        }
        block["ci"] = ci
        if replicates:
            rep: dict[str, Any] = {
                "coefficients": {nm: _round_list(reps[k]) for k, nm in enumerate(names)},
                "sigma": _round_list(reps[p]),
            }
            if sigma_model == "abs-residual":
                rep["sigma_coefficients"] = {
                    "intercept": _round_list(reps[p + 1]),
                    "ln_ductility": _round_list(reps[p + 2]),
                }
            block["replicates"] = rep
    else:
        block["ci"] = None
    return block


# --------------------------------------------------------------------------- #
# Whole study
# --------------------------------------------------------------------------- #
def _native(v: Any) -> Any:
    """A JSON-friendly Python value for a group key (NaN -> None)."""
    if v is None:
        return None
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, (np.integer, int)):
        return int(v)
    if isinstance(v, (np.floating, float)):
        return None if not np.isfinite(v) else float(v)
    if pd.isna(v):
        return None
    return str(v)


def _group_rng(seed: int, key: Any) -> np.random.Generator:
    """A generator per group, so a group's intervals do not depend on the other groups."""
    tag = zlib.crc32(json.dumps(key, sort_keys=True, default=str).encode())
    return np.random.default_rng([int(seed), tag])


def fit_results(
    rows: pd.DataFrame,
    *,
    by: Sequence[str] = (),
    ductility_bins: Sequence[float] | None = None,
    target_pct: float | None = None,
    confidence_level: float = _DEFAULT_CONFIDENCE,
    n_resamples: int = _DEFAULT_RESAMPLES,
    method: str = "BCa",
    gof_statistic: str = "ad",
    regression: str | None = "ductility",
    sigma_model: str = "constant",
    seed: int = 0,
    replicates: bool = True,
    source: str | None = None,
    excluded: dict[str, int] | None = None,
    progress: bool = False,
) -> FitsDocument:
    """Fit every group of a results table and build the fits document.

    Groups: one pooled group of all rows (``group == {}``), then one per
    combination of the ``by`` columns, then, when ``ductility_bins`` is given,
    one per combination of the ``by`` columns and the ductility bin (column
    ``ductility_bin``, labels from :func:`ductility_bin_labels`). Groups that
    cannot be fitted (e.g. all censored, fewer than two uncensored delays)
    are listed under ``skipped``.

    Fits JSON format (``format == "rths-fits"``, ``format_version == 1``)::

        {
          "format": "rths-fits", "format_version": 1,
          "estimator": str,                 # ESTIMATOR: how mu, sigma, CIs are computed
          "rths_version": str, "source": str, "created_utc": str,
          "target_pct": float,              # MAX-error target, %
          "by": [str], "ductility_bins": [float] | null,
          "bootstrap": {"confidence_level", "method", "n_resamples", "seed",
                        "cluster": str},
          "excluded": {"status_not_ok": int, "no_critical_delay": int,
                       "other_target": int},
          "groups": [{
              "group": {column: value},     # {} = all rows pooled
              "n": int, "n_censored": int, "n_clusters": int,
              "mu": float,                  # mean of ln(tau_c / 1 s)
              "sigma": float,               # std of ln(tau_c)
              "median_s": float,            # exp(mu), s
              "ci": {"mu": [lo, hi], "sigma": [lo, hi], "median_s": [lo, hi],
                     "confidence_level": float, "method": str,
                     "n_resamples": int, "n_degenerate": int} | null,
              "se": {"mu": float, "sigma": float},          # bootstrap std errors
              "replicates": {"mu": [float], "sigma": [float]},  # bootstrap (mu, sigma)
              "gof": {"statistic": float, "pvalue": float, "test": str} | null,
              "target_pct": float,
              "ductility_bin_range": [lo|null, hi|null],    # ductility_bin groups only
              "note": str                   # optional: why ci/gof are missing
          }],
          "skipped": [{"group", "n", "n_censored", "reason"}],
          "ductility_regression": {...} | null,  # see fit_ductility_regression
          "notes": [str]                    # e.g. why the regression is missing
        }

    The ``ductility_regression`` block: ``model`` (formula), ``covariates``
    (``["ln_ductility"]`` or ``["ln_ductility", "ln_natural_frequency"]``),
    ``coefficients`` (``{"intercept", "ln_ductility"[, "ln_natural_frequency"]}``,
    for ``ln`` of s), ``sigma`` (residual sigma, MLE), ``sigma_model``
    (``"constant"`` or ``"abs-residual"``), ``sigma_coefficients`` (null or
    ``{"intercept", "ln_ductility"}`` of ``sigma(D)``), ``n``, ``n_censored``,
    ``n_clusters``, ``target_pct``, ``ductility_range`` (and
    ``natural_frequency_range``), ``ci`` (``coefficients`` -> [lo, hi],
    ``sigma``, ``confidence_level``, ``method``) and ``replicates``
    (bootstrap ``coefficients`` -> list, ``sigma`` list[, ``sigma_coefficients``]).

    Parameters
    ----------
    rows : DataFrame
        Usable rows (from :func:`load_results`).
    by : sequence of str
        Columns to group by (any study column).
    ductility_bins : sequence of float, optional
        Bin edges for a ``ductility_bin`` grouping of the ``ductility`` column.
    target_pct : float, optional
        Keep only rows of this MAX-error target, %; required if the table
        holds several targets.
    confidence_level, n_resamples, method, gof_statistic
        See :func:`fit_group`.
    regression : {"ductility", "ductility+frequency", None}
        Which ductility regression to add (None: none). If "ductility" is
        asked for but the table has no varying ductility, it is skipped.
    sigma_model : str
        See :func:`fit_ductility_regression`.
    seed : int
        Seed of the bootstrap and Monte-Carlo GoF generators (each group gets
        its own stream from the seed and its key, so results do not depend on
        which other groups are fitted).
    replicates : bool
        Store bootstrap replicates (needed for assessment bounds from
        replicates; without them bounds come from the CI box).
    source : str, optional
        Where the rows came from (recorded).
    excluded : dict, optional
        Exclusion counts from :func:`load_results` (recorded).
    progress : bool
        Show a progress bar of the fits (groups, then the regression) on
        stderr, when stderr is a terminal.

    Returns
    -------
    FitsDocument
        The fits document (:mod:`rths.stats.fits`): typed, with its JSON I/O
        (:meth:`~rths.stats.fits.FitsDocument.write`) and selection of groups.
    """
    rows = rows.copy()
    excluded = dict(excluded or {})
    targets = sorted(float(t) for t in pd.unique(rows["target_pct"]))
    if target_pct is None:
        if len(targets) > 1:
            raise RthsInputError(
                "results hold several targets ("
                + ", ".join(f"{t:g}" for t in targets)
                + " %); choose one with --target"
            )
        target = targets[0]
    else:
        target = float(target_pct)
        if not any(math.isclose(target, t) for t in targets):
            raise RthsInputError(
                f"no rows with target {target:g} % (targets present: "
                + ", ".join(f"{t:g}" for t in targets)
                + ")"
            )
    sel = np.isclose(rows["target_pct"].to_numpy(dtype=float), target)
    excluded["other_target"] = int((~sel).sum())
    rows = rows.loc[sel]

    plain_by = [b for b in by if b and b != "ductility_bin"]
    if "ductility_bin" in by and ductility_bins is None:
        raise RthsInputError(
            "grouping by ductility_bin needs ductility bin edges (--ductility-bins)"
        )
    if ductility_bins is not None:
        if "ductility" not in rows.columns:
            raise RthsInputError("results have no 'ductility' column for --ductility-bins")
        rows["ductility_bin"] = ductility_bin_labels(rows["ductility"], ductility_bins).values
    by = plain_by + (["ductility_bin"] if ductility_bins is not None else [])
    unknown = [b for b in by if b not in rows.columns]
    if unknown:
        raise RthsInputError(
            f"cannot group by {', '.join(unknown)}: no such column (columns: "
            + ", ".join(map(str, rows.columns))
            + ")"
        )
    if len(set(by)) != len(by):
        raise RthsInputError(f"a grouping column is repeated: {by}")

    kw = dict(
        confidence_level=confidence_level,
        n_resamples=n_resamples,
        method=method,
        gof_statistic=gof_statistic,
    )
    groups: list[GroupEntry] = []
    skipped: list[dict[str, Any]] = []

    def add(sub: pd.DataFrame, key: dict[str, Any]) -> None:
        try:
            fit = fit_group(sub, key, rng=_group_rng(seed, key), **kw)
        except RthsInputError as exc:
            skipped.append(
                {
                    "group": key,
                    "n": int(len(sub)),
                    "n_censored": int(sub["censored"].sum()),
                    "reason": str(exc),
                }
            )
            return
        groups.append(GroupEntry.from_dict(fit.to_dict(replicates=replicates)))

    jobs: list[tuple[pd.DataFrame, dict[str, Any]]] = [(rows, {})]
    # Levels: the by-columns alone, then (with bins) the by-columns x ductility bin.
    levels = [plain_by] if plain_by else []
    if ductility_bins is not None:
        levels.append(plain_by + ["ductility_bin"])
    for level in levels:
        parts = [
            (key if isinstance(key, tuple) else (key,), sub)
            for key, sub in rows.groupby(level, dropna=False, sort=True)
        ]
        # reading order (bins by their lower edge, not as text: "<1", "[1, 2)", ..., ">=8")
        parts.sort(key=lambda p: tuple(map(group_sort_key, level, p[0])))
        for key, sub in parts:
            gkey = {b: _native(v) for b, v in zip(level, key, strict=True)}
            if "ductility_bin" in gkey and gkey["ductility_bin"] is None:
                continue  # rows without a ductility belong to no bin
            jobs.append((sub, gkey))
    bar = _progress_bar(len(jobs) + bool(regression), "fit", progress)
    for sub, gkey in jobs:
        add(sub, gkey)
        if bar is not None:
            bar.update(1)
    if not groups:
        raise RthsInputError(
            "no group could be fitted: " + "; ".join(s["reason"] for s in skipped[:3])
        )

    reg_block = None
    notes: list[str] = []
    if regression:
        if regression not in ("ductility", "ductility+frequency"):
            raise RthsInputError(
                f"regression must be ductility, ductility+frequency or none, got {regression!r}"
            )
        with_f = regression == "ductility+frequency"
        try:
            reg_block = fit_ductility_regression(
                rows,
                with_frequency=with_f,
                sigma_model=sigma_model,
                confidence_level=confidence_level,
                n_resamples=n_resamples,
                method=method,
                rng=_group_rng(seed, "ductility_regression"),
                replicates=replicates,
            )
        except RthsInputError as exc:
            if with_f or sigma_model != "constant":
                raise  # asked for explicitly: the user should hear why it failed
            notes.append(f"no ductility regression: {exc}")
    if bar is not None:
        bar.close()
    return FitsDocument(
        format=FITS_FORMAT,
        format_version=FITS_FORMAT_VERSION,
        estimator=ESTIMATOR,
        rths_version=__version__,
        source=source,
        created_utc=datetime.now(timezone.utc).isoformat(timespec="seconds"),
        target_pct=target,
        by=by,
        ductility_bins=list(map(float, ductility_bins)) if ductility_bins else None,
        bootstrap={
            "confidence_level": float(confidence_level),
            "method": method,
            "n_resamples": int(n_resamples),
            "seed": int(seed),
            "cluster": "record (record set from record_id + record number; "
            "components a/b together)",
        },
        excluded=excluded,
        groups=tuple(groups),
        skipped=skipped,
        ductility_regression=None
        if reg_block is None
        else DuctilityRegression.from_dict(reg_block),
        notes=notes,
    )


def _progress_bar(total: int, unit: str, enabled: bool):
    """A tqdm bar on stderr, or None when disabled or stderr is not a terminal."""
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm  # here: only with a bar on a terminal; keeps `import rths.stats` lean

    return tqdm(total=total, unit=unit, file=sys.stderr, dynamic_ncols=True, leave=False)


def write_fits(doc: FitsDocument | dict[str, Any], path: str | Path) -> Path:
    """Write a fits document (see :func:`fit_results`) as JSON; NaN becomes null.

    :meth:`rths.stats.fits.FitsDocument.write`, also for a document given as a dict
    (checked first).
    """
    return FitsDocument.coerce(doc).write(path)


def read_fits(path: str | Path) -> FitsDocument:
    """Read and check a fits JSON document: :meth:`rths.stats.fits.FitsDocument.read`.

    Raises
    ------
    RthsInputError
        If the file is missing, not JSON, or not a fits document of a known
        format version (the message names the file).
    """
    return FitsDocument.read(path)


# --------------------------------------------------------------------------- #
# Synthetic results, for tests and examples
# --------------------------------------------------------------------------- #
def make_synthetic_results(
    *,
    n_records: int = 22,
    mu: float = math.log(0.02),
    sigma: float = 0.5,
    rho: float = 0.5,
    censor_at_s: float | None = None,
    ductility_slope: float = 0.0,
    frequencies: Sequence[float] = (1.0,),
    presets: Sequence[str] = ("moderate",),
    target_pct: float = 10.0,
    n_errors: int = 0,
    seed: int = 0,
) -> pd.DataFrame:
    """A synthetic ``results.parquet`` table with a known lognormal law.

    For every record ``r`` (components a and b), frequency and preset:
    ``ln tau = mu + ductility_slope * ln(ductility) + sigma * (sqrt(rho) Z_r +
    sqrt(1 - rho) E)`` with independent standard normals, so ``rho`` is the
    correlation within a record and, for ``ductility_slope == 0``, ``ln tau ~
    N(mu, sigma**2)``. Ductility demands are lognormal around 2.5. Delays above
    ``censor_at_s`` are right-censored at it. The last ``n_errors`` rows get
    ``status == "error"``.

    Returns
    -------
    DataFrame
        Columns of the batch study's results table.
    """
    rng = np.random.default_rng(seed)
    recs = []
    for r in range(1, n_records + 1):
        zr = rng.standard_normal()
        for freq in frequencies:
            for preset in presets:
                for comp in ("a", "b"):
                    duct = float(np.exp(math.log(2.5) + 0.6 * rng.standard_normal()))
                    eps = math.sqrt(rho) * zr + math.sqrt(1 - rho) * rng.standard_normal()
                    lt = mu + ductility_slope * math.log(duct) + sigma * eps
                    recs.append((r, comp, float(freq), str(preset), duct, math.exp(lt)))
    rows = []
    for k, (r, comp, freq, preset, duct, tau) in enumerate(recs):
        cens = censor_at_s is not None and tau > censor_at_s
        rows.append(
            {
                "task_id": f"t{k:05d}",
                "record_id": f"farfield/{r}/{comp}",
                "record": r,
                "component": comp,
                "event": f"event {r}",
                "station": f"station {r}{comp}",
                "pga_g": 0.3 + 0.01 * r,
                "natural_frequency": freq,
                "damping_ratio": 0.05,
                "preset": preset,
                "scale": 1.0,
                "yield_displacement": 0.01,
                "strength_ratio": math.nan,
                "actuator": "delay",
                "integrator": "newmark",
                "dt": 1.0 / 1024,
                "target_pct": float(target_pct),
                "critical_delay_s": float(censor_at_s) if cens else tau,
                "censored": bool(cens),
                "ductility": duct,
                "ductility_at_critical": duct * 1.05,
                "status": "ok",
                "error": None,
                "engine": "native",
                "rths_version": __version__,
            }
        )
    df = pd.DataFrame(rows)
    if n_errors:
        idx = df.index[-n_errors:]
        df.loc[idx, "status"] = "error"
        df.loc[idx, "error"] = "synthetic failure"
        df.loc[idx, "critical_delay_s"] = math.nan
    return df
