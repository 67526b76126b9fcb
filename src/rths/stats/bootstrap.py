"""Cluster bootstrap of a lognormal fit, resampling whole ground-motion records.

The two horizontal components a/b of a FEMA P695 record are correlated, so
confidence intervals resample records (clusters), not runs
(:func:`cluster_bootstrap`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats as sps

from ..errors import RthsInputError
from .lognormal import _as_delays, censored_normal_mle

__all__ = ["BootstrapSummary", "cluster_bootstrap"]

_DEFAULT_CONFIDENCE = 0.95
_DEFAULT_RESAMPLES = 2000
_MIN_CLUSTERS_FOR_CI = 3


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
