"""The lognormal fit of one group of runs: :class:`GroupFit`, :func:`fit_group`."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ..errors import RthsInputError
from .bootstrap import (
    _DEFAULT_CONFIDENCE,
    _DEFAULT_RESAMPLES,
    _MIN_CLUSTERS_FOR_CI,
    BootstrapSummary,
    cluster_bootstrap,
)
from .fitsdocument import ductility_bin_range
from .gof import lognormal_gof
from .lognormal import fit_lognormal
from .results import cluster_keys

__all__ = ["GroupFit", "fit_group"]


@dataclass
class GroupFit:
    """Lognormal fit of the critical delays of one group of runs.

    The fit as computed (with the full bootstrap result); the fits document
    stores it as a :class:`rths.stats.fitsdocument.GroupEntry` (:meth:`to_dict`).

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
