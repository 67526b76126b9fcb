"""Probability that an RTHS result is off by more than the target, given its delay.

With critical delays ``tau_c`` lognormal, ``ln tau_c ~ N(mu, sigma**2)``, a test
run with actuator delay ``d`` has a MAX error above the target exactly when its
critical delay is below ``d`` (Ryan, Chen & Richardson, ICASP12 2015, eq. 7)::

    P(MAX error > target | delay d) = P(tau_c < d) = Phi((ln d - mu) / sigma)

and the allowable delay for a probability ``p`` is its inverse,
``d_p = exp(mu + sigma * Phi^-1(p))``.

Confidence bounds come from the fit's uncertainty:

* preferably from the cluster-bootstrap replicates of ``(mu, sigma)`` stored in
  the fits JSON: the formula is evaluated for each replicate and the
  percentile interval of the results is reported (this keeps the correlation
  between ``mu`` and ``sigma``);
* otherwise from the confidence box ``[mu_lo, mu_hi] x [sigma_lo, sigma_hi]``:
  the formula is monotone in each parameter, so its extremes over the box are
  at its corners; these bounds are usually wider than the replicate ones
  (the box ignores the correlation and its joint level is above the nominal
  one), but not guaranteed to be: BCa intervals of mu and sigma are not the
  percentiles of the replicates.

Parameters ``mu``, ``sigma`` refer to ``ln(delay / 1 s)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats as sps

from ..errors import RthsInputError, require_delay, require_positive
from .fitsdocument import DuctilityRegression, FitsDocument, GroupEntry, describe_group

__all__ = [
    "DuctilityLaw",
    "allowable_delay",
    "assess",
    "describe_group",
    "ductility_law",
    "fit_parameters",
    "probability_of_exceedance",
    "regression_parameters",
    "select_group",
]


def probability_of_exceedance(delay_s: Any, mu: Any, sigma: Any) -> Any:
    """P(MAX error > target | delay) = ``Phi((ln delay - mu) / sigma)``.

    Parameters
    ----------
    delay_s : float or array_like
        Actuator delay, s (> 0).
    mu, sigma : float or array_like
        Lognormal parameters of the critical delay (``ln`` of s); broadcast
        against ``delay_s``.

    Returns
    -------
    float or ndarray
        The probability, in [0, 1].
    """
    d = np.asarray(delay_s, dtype=float)
    if np.any(~(d > 0)):
        raise RthsInputError(f"delay must be > 0 s, got {delay_s!r}")
    out = sps.norm.cdf((np.log(d) - np.asarray(mu, float)) / np.asarray(sigma, float))
    return float(out) if np.ndim(out) == 0 else out


def allowable_delay(probability: Any, mu: Any, sigma: Any) -> Any:
    """Delay at which P(MAX error > target) equals ``probability``, s.

    The inverse of :func:`probability_of_exceedance`:
    ``exp(mu + sigma * Phi^-1(probability))``.

    Parameters
    ----------
    probability : float or array_like
        Target probability of exceedance, in (0, 1).
    mu, sigma : float or array_like
        Lognormal parameters (``ln`` of s).

    Returns
    -------
    float or ndarray
        The allowable delay, s.
    """
    p = np.asarray(probability, dtype=float)
    if np.any(~((p > 0) & (p < 1))):
        raise RthsInputError(f"probability must be in (0, 1), got {probability!r}")
    out = np.exp(np.asarray(mu, float) + np.asarray(sigma, float) * sps.norm.ppf(p))
    return float(out) if np.ndim(out) == 0 else out


# --------------------------------------------------------------------------- #
# Picking the fit
# --------------------------------------------------------------------------- #
# describe_group (from rths.stats.fitsdocument, imported above) names a group in messages.


def parse_group_args(items: Sequence[str] | None) -> dict[str, str]:
    """Parse ``["KEY=VALUE", ...]`` into a dict, raising on malformed items."""
    out: dict[str, str] = {}
    for item in items or ():
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise RthsInputError(f"--group: expected KEY=VALUE, got {item!r}")
        out[key.strip()] = value.strip()
    return out


def select_group(
    fits: FitsDocument | Mapping[str, Any],
    criteria: Mapping[str, str] | None = None,
    *,
    target_pct: float | None = None,
) -> GroupEntry:
    """The fit group whose ``group`` keys are exactly ``criteria``'s and match their values.

    Without criteria the pooled group (``group == {}``) is used. Values are
    compared as numbers where the stored value is numeric; a ``ductility_bin``
    group also matches a ductility value inside the bin
    (:meth:`rths.stats.fitsdocument.FitsDocument.group`, for a document or its dict).

    Parameters
    ----------
    fits : FitsDocument or mapping
        A fits document (:func:`rths.stats.read_fits`).
    criteria : mapping of str to str, optional
        ``{column: value}`` as typed on the command line.
    target_pct : float, optional
        The MAX-error target, % (needed only if the file holds several).

    Returns
    -------
    GroupEntry
        The group entry.

    Raises
    ------
    RthsInputError
        If no group, or more than one, matches.
    """
    return FitsDocument.coerce(fits).group(criteria, target_pct=target_pct)


def fit_parameters(group: GroupEntry | Mapping[str, Any]) -> dict[str, Any]:
    """``mu``, ``sigma`` and their uncertainty description from a group entry.

    Parameters
    ----------
    group : GroupEntry or mapping
        A group of a fits document (or its dict).

    Returns
    -------
    dict
        ``mu``, ``sigma``, ``mu_reps``/``sigma_reps`` (ndarray or None),
        ``mu_ci``/``sigma_ci`` (pair or None), ``confidence_level``.
    """
    g = GroupEntry.from_dict(group)
    mu, sigma = g.mu, g.sigma
    if mu is None or sigma is None or not sigma > 0:
        raise RthsInputError(f"group {g.label} has no usable fit")
    ci = g.ci or {}
    reps = g.replicate_arrays()
    return {
        "mu": float(mu),
        "sigma": float(sigma),
        "mu_reps": None if reps is None else reps[0],
        "sigma_reps": None if reps is None else reps[1],
        "mu_ci": ci.get("mu"),
        "sigma_ci": ci.get("sigma"),
        "confidence_level": ci.get("confidence_level"),
    }


def regression_parameters(
    reg: DuctilityRegression | Mapping[str, Any],
    ductility: float,
    frequency_hz: float | None = None,
) -> dict[str, Any]:
    """``mu(D)``, ``sigma(D)`` (and replicates) from a ductility-regression block.

    Parameters
    ----------
    reg : DuctilityRegression or mapping
        The ``ductility_regression`` of a fits document (or its dict, as
        :func:`rths.stats.fit_ductility_regression` returns it).
    ductility : float
        Ductility demand D (-), > 0.
    frequency_hz : float, optional
        Natural frequency, Hz; required if the regression has it as covariate.

    Returns
    -------
    dict
        As :func:`fit_parameters` (``mu_ci``/``sigma_ci`` None), plus
        ``extrapolated`` (True if D or f is outside the fitted range).
    """
    if not ductility > 0:
        raise RthsInputError(f"ductility must be > 0, got {ductility!r}")
    reg = DuctilityRegression.from_dict(reg)
    covs = list(reg.covariates or [])
    x = {"intercept": 1.0, "ln_ductility": math.log(ductility)}
    extrapolated = not _inside(ductility, reg.ductility_range)
    if reg.uses_frequency:
        if frequency_hz is None:
            raise RthsInputError(
                "the ductility regression also depends on natural frequency: give --freq"
            )
        if not frequency_hz > 0:
            raise RthsInputError(f"frequency must be > 0 Hz, got {frequency_hz!r}")
        x["ln_natural_frequency"] = math.log(frequency_hz)
        extrapolated |= not _inside(frequency_hz, reg.natural_frequency_range)
    names = ["intercept", *covs]
    coef = reg.coefficients
    mu = sum(float(coef[nm]) * x[nm] for nm in names)
    xs = np.array([1.0, x["ln_ductility"]])
    model = reg.sigma_model

    def sigma_of(sig: Any, sc: Any) -> Any:
        if model == "abs-residual":
            return np.asarray(sc[0]) * xs[0] + np.asarray(sc[1]) * xs[1]
        return np.asarray(sig, float)

    sc = reg.sigma_coefficients or {}
    sigma = float(sigma_of(reg.sigma, (sc.get("intercept"), sc.get("ln_ductility"))))
    if not sigma > 0:
        raise RthsInputError(
            f"the sigma model gives sigma = {sigma:.3g} <= 0 at ductility {ductility:g} "
            f"(fitted range {reg.ductility_range})"
        )
    reps = reg.replicates or {}
    mu_r = sg_r = None
    if reps.get("coefficients") and reps.get("sigma"):
        rc = reps["coefficients"]
        mu_r = sum(np.asarray(rc[nm], float) * x[nm] for nm in names)
        rsc = reps.get("sigma_coefficients") or {}
        sg_r = sigma_of(reps["sigma"], (rsc.get("intercept"), rsc.get("ln_ductility")))
        sg_r = np.asarray(sg_r, float)
        keep = np.isfinite(mu_r) & np.isfinite(sg_r) & (sg_r > 0)
        mu_r, sg_r = mu_r[keep], sg_r[keep]
    ci = reg.ci or {}
    return {
        "mu": float(mu),
        "sigma": sigma,
        "mu_reps": mu_r,
        "sigma_reps": sg_r,
        "mu_ci": None,
        "sigma_ci": None,
        "confidence_level": ci.get("confidence_level"),
        "extrapolated": bool(extrapolated),
    }


def _inside(x: float, rng: Sequence[float] | None) -> bool:
    return rng is None or (rng[0] <= x <= rng[1])


# --------------------------------------------------------------------------- #
# Bounds
# --------------------------------------------------------------------------- #
def _bounds(
    f: Any,
    params: Mapping[str, Any],
    confidence_level: float,
    extra: np.ndarray | None = None,
) -> tuple[list[float] | None, str | None]:
    """Percentile bounds of ``f(mu, sigma[, extra])`` over replicates, else the CI box."""
    alpha = (1 - confidence_level) / 2
    if params.get("mu_reps") is not None and len(params["mu_reps"]) > 1:
        mu_r, sg_r = params["mu_reps"], params["sigma_reps"]
        vals = f(mu_r, sg_r) if extra is None else f(mu_r, sg_r, extra)
        lo, hi = np.quantile(vals, [alpha, 1 - alpha])
        return [float(lo), float(hi)], "bootstrap replicates (percentile)"
    if params.get("mu_ci") and params.get("sigma_ci"):
        corners = [
            f(m, s) for m in params["mu_ci"] for s in params["sigma_ci"] if s is not None and s > 0
        ]
        if corners:
            return [float(min(corners)), float(max(corners))], "corners of the (mu, sigma) CI box"
    return None, None


def probability_bounds(
    group: GroupEntry | Mapping[str, Any], delay_s: float, confidence_level: float | None = None
) -> tuple[list[float] | None, str | None]:
    """Confidence bounds of P(MAX error > target | delay) for one fitted group.

    From the group's bootstrap replicates of (mu, sigma) when stored
    (percentiles of Phi over the replicates), else from the corners of its
    (mu, sigma) confidence box; ``(None, None)`` when the fit has neither.

    Parameters
    ----------
    group : GroupEntry or mapping
        A group entry of a fits document.
    delay_s : float
        Actuator delay d > 0 [s].
    confidence_level : float, optional
        Default: the group's own CI level (0.95 if it has none).
    """
    d = require_positive("delay", delay_s)
    params = fit_parameters(group)
    level = confidence_level or params.get("confidence_level") or 0.95
    return _bounds(lambda m, sg: probability_of_exceedance(d, m, sg), params, float(level))


def assess(
    fits: FitsDocument | Mapping[str, Any],
    delay_s: float | None = None,
    *,
    group: Mapping[str, str] | None = None,
    ductility: float | None = None,
    frequency_hz: float | None = None,
    probability: float | None = None,
    target_pct: float | None = None,
    delay_stderr_s: float | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Probability of exceedance (and/or allowable delay) from a fits document.

    Parameters
    ----------
    fits : FitsDocument or mapping
        A fits document (:func:`rths.stats.read_fits`).
    delay_s : float, optional
        Observed actuator delay, s (> 0).
    group : mapping of str to str, optional
        Fit group to use (see :func:`select_group`); default the pooled one.
    ductility : float, optional
        Ductility demand of the test; uses the ductility regression instead
        of a group.
    frequency_hz : float, optional
        Natural frequency, Hz (for a regression with a frequency covariate).
    probability : float, optional
        Target probability for the allowable delay, in (0, 1).
    target_pct : float, optional
        MAX-error target, % (needed only if the fits hold several).
    delay_stderr_s : float, optional
        Standard error of an estimated delay, s. If given, bounds that also
        carry the delay's uncertainty are added
        (``probability_bounds_with_delay_uncertainty``): each bootstrap
        replicate is paired with a delay drawn from ``N(delay, stderr**2)``.
    seed : int
        Seed of those draws.

    Returns
    -------
    dict
        ``probability_of_exceedance``, ``probability_bounds`` ([lo, hi] or
        None), ``confidence_level``, ``bounds_method``, ``mu``, ``sigma``,
        ``median_s``, ``target_pct``, ``delay_s``, ``fit`` (``"group"`` or
        ``"ductility_regression"``), ``group`` or ``ductility``; with
        ``probability``: ``allowable_delay_s`` and its bounds.
    """
    if delay_s is None and probability is None:
        raise RthsInputError("give a delay (or an experiment) or a probability")
    if delay_s is not None:
        delay_s = require_delay("delay", delay_s, positive=True)
    if probability is not None and not 0 < probability < 1:
        raise RthsInputError(f"probability must be in (0, 1), got {probability!r}")
    doc = FitsDocument.coerce(fits)
    out: dict[str, Any] = {}
    if ductility is not None:
        if group:
            raise RthsInputError(
                "a ductility (--ductility or --yield-disp) selects the ductility regression; "
                "give either it or --group, not both"
            )
        reg = doc.ductility_regression
        if reg is None:
            raise RthsInputError(
                "the fits file has no ductility regression (fit with ductility data)"
            )
        tgt = float(reg.target_pct)
        if target_pct is not None and not math.isclose(tgt, float(target_pct)):
            raise RthsInputError(f"the ductility regression is for target {tgt:g} %")
        params = regression_parameters(reg, ductility, frequency_hz)
        out.update(fit="ductility_regression", ductility=float(ductility))
        if frequency_hz is not None:
            out["frequency_hz"] = float(frequency_hz)
        out["extrapolated"] = params["extrapolated"]
    else:
        g = doc.group(group, target_pct=target_pct)
        params = fit_parameters(g)
        tgt = float(g.target_pct)
        out.update(fit="group", group=dict(g.group))
    conf = params.get("confidence_level") or (doc.bootstrap or {}).get("confidence_level", 0.95)
    mu, sigma = params["mu"], params["sigma"]
    out.update(
        target_pct=tgt,
        mu=mu,
        sigma=sigma,
        median_s=math.exp(mu),
        confidence_level=float(conf),
    )
    method = None
    if delay_s is not None:
        d = float(delay_s)
        out["delay_s"] = d
        out["probability_of_exceedance"] = probability_of_exceedance(d, mu, sigma)
        bounds, method = _bounds(lambda m, s: probability_of_exceedance(d, m, s), params, conf)
        out["probability_bounds"] = bounds
        if delay_stderr_s is not None and delay_stderr_s > 0 and params.get("mu_reps") is not None:
            rng = np.random.default_rng(seed)
            n = len(params["mu_reps"])
            # Delays are positive; a draw <= 0 means the test leads: no exceedance.
            draws = d + delay_stderr_s * rng.standard_normal(n)

            def p_with_delay(m: Any, s: Any, dd: np.ndarray) -> np.ndarray:
                z = (np.log(np.maximum(dd, 1e-300)) - m) / s
                return np.where(dd > 0, sps.norm.cdf(z), 0.0)

            wb, _ = _bounds(p_with_delay, params, conf, extra=draws)
            out["probability_bounds_with_delay_uncertainty"] = wb
    if probability is not None:
        out["probability"] = float(probability)
        out["allowable_delay_s"] = allowable_delay(probability, mu, sigma)
        ab, m2 = _bounds(lambda m, s: allowable_delay(probability, m, s), params, conf)
        out["allowable_delay_bounds_s"] = ab
        method = method or m2
    out["bounds_method"] = method
    return out


# --------------------------------------------------------------------------- #
# The law at a ductility (the per-scale Table 4)
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class DuctilityLaw:
    """``(mu, sigma)`` of ``ln tau_c`` at a ductility demand, from a fits document.

    From the document's ductility regression (``mu(D)``, ``sigma(D)``,
    :func:`regression_parameters`) when it has one for its target, else the
    pooled group's ``mu``, ``sigma`` for every ductility. Made by
    :func:`ductility_law`.

    Attributes
    ----------
    source : str
        ``"ductility_regression"`` or ``"pooled group"``.
    regression : DuctilityRegression or None
    pooled : GroupEntry or None
        The pooled group (when there is no regression).
    """

    source: str
    regression: DuctilityRegression | None = None
    pooled: GroupEntry | None = None

    @property
    def uses_frequency(self) -> bool:
        """True if ``mu(D)`` also needs the natural frequency (regression covariate)."""
        return self.regression is not None and self.regression.uses_frequency

    def parameters(
        self, ductility: float, frequency_hz: float | None = None
    ) -> tuple[float, float]:
        """``(mu, sigma)`` at ductility demand ``ductility`` (-) [and frequency, Hz].

        ``(nan, nan)`` for a non-finite ductility with the regression (no run
        of that scale had a ductility).
        """
        if self.regression is None:
            return float(self.pooled.mu), float(self.pooled.sigma)
        if not math.isfinite(ductility):
            return math.nan, math.nan
        par = regression_parameters(self.regression, ductility, frequency_hz)
        return par["mu"], par["sigma"]

    def probability(
        self, delay_s: float, ductility: float, frequency_hz: float | None = None
    ) -> float:
        """P(MAX error > target | delay ``delay_s`` [s], ductility demand) (NaN if unknown)."""
        mu, sigma = self.parameters(ductility, frequency_hz)
        return probability_of_exceedance(delay_s, mu, sigma) if math.isfinite(mu) else math.nan


def ductility_law(fits: FitsDocument | Mapping[str, Any]) -> DuctilityLaw:
    """The :class:`DuctilityLaw` of a fits document: its regression, else its pooled group.

    Raises
    ------
    RthsInputError
        If the document has neither a ductility regression for its target nor
        a pooled group.
    """
    doc = FitsDocument.coerce(fits)
    reg = doc.regression_for(doc.target_pct)
    if reg is not None:
        return DuctilityLaw("ductility_regression", regression=reg)
    pooled = doc.pooled()
    if pooled is None:
        raise RthsInputError(
            "the fits document has neither a ductility regression nor a pooled group"
        )
    return DuctilityLaw("pooled group", pooled=pooled)
