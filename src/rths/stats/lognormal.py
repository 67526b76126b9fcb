"""Censored maximum likelihood of a lognormal law of critical delays.

Over a ground-motion suite the critical delays follow a lognormal law,
``ln tau_c ~ N(mu, sigma**2)`` (Ryan, Chen & Richardson, ICASP12 2015).
:func:`fit_lognormal` fits ``mu`` and ``sigma`` by maximum likelihood, with
right-censored runs (the error never reached the target within the searched
delays) entering through the survival function; :func:`censored_normal_mle`
is the same for a normal linear model (the ductility regression). Delays are
in seconds; ``mu`` is the mean of ``ln(tau / 1 s)``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
from scipy import optimize, special
from scipy import stats as sps

from ..errors import RthsInputError

__all__ = ["censored_normal_mle", "fit_lognormal"]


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
