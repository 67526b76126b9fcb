"""Regression of ``ln tau_c`` on ``ln`` (ductility demand): :func:`fit_ductility_regression`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pandas as pd

from ..errors import RthsInputError
from .bootstrap import (
    _DEFAULT_CONFIDENCE,
    _DEFAULT_RESAMPLES,
    _MIN_CLUSTERS_FOR_CI,
    _bootstrap_cis,
    _cluster_codes,
    _counts,
)
from .groups import _round_list
from .lognormal import censored_normal_mle
from .results import cluster_keys

__all__ = ["fit_ductility_regression"]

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
