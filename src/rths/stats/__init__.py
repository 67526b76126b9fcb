"""Statistics: lognormal fits of critical delays, reliability, measured delays.

The critical delay ``tau_c`` of a run is the actuator delay at which the MAX
error reaches the target (e.g. 10 %). Over a ground-motion suite the critical
delays follow a lognormal law, ``ln tau_c ~ N(mu, sigma**2)`` (Ryan, Chen &
Richardson, ICASP12 2015). Delays are in seconds throughout; ``mu`` is the
mean of ``ln(tau / 1 s)``.

``results``
    reading a study's results table: usable rows, clusters, ductility bins.
``lognormal``
    censored maximum likelihood of the lognormal law (:func:`fit_lognormal`).
``bootstrap``
    confidence intervals by a cluster bootstrap over ground-motion records.
``gof``
    goodness of fit and Q-Q plot data.
``groups``
    the fit of one group of runs (:func:`fit_group`).
``regression``
    regression of ``ln tau_c`` on ``ln`` (ductility demand).
``fitting``
    the whole study (:func:`fit_results`), :func:`write_fits`, :func:`read_fits`.
``synthetic``
    synthetic results tables with a known law, for tests and examples.
``fitsdocument``
    the fits document: typed, with its JSON I/O and the selection of groups.
``reliability``
    probability of exceedance and allowable delay from the fits.
``measured``
    delay and ductility demand estimated from a real test's records.

The public names of these modules are available here
(``from rths import stats; stats.fit_results(...)``). They are loaded on first
use, each from its module: most import pandas, which the ``rths`` command
does not load to start, while :mod:`~rths.stats.fitsdocument`,
:mod:`~rths.stats.lognormal`, :mod:`~rths.stats.gof` and
:mod:`~rths.stats.reliability` need only numpy and scipy.
"""

from __future__ import annotations

import importlib
from typing import Any

_SUBMODULES = (
    "bootstrap",
    "fitsdocument",
    "fitting",
    "gof",
    "groups",
    "lognormal",
    "measured",
    "regression",
    "reliability",
    "results",
    "synthetic",
)

#: Where each name of ``rths.stats`` lives (loaded on first use).
_NAMES = {
    "FITS_FORMAT": "fitsdocument",
    "FitsDocument": "fitsdocument",
    "ductility_bin_range": "fitsdocument",
    "group_sort_key": "fitsdocument",
    "censored_normal_mle": "lognormal",
    "fit_lognormal": "lognormal",
    "BootstrapSummary": "bootstrap",
    "cluster_bootstrap": "bootstrap",
    "lognormal_gof": "gof",
    "GOF_LEVEL": "gof",
    "poor_fit": "gof",
    "qq_data": "gof",
    "cluster_keys": "results",
    "ductility_bin_labels": "results",
    "load_results": "results",
    "select_usable_rows": "results",
    "GroupFit": "groups",
    "fit_group": "groups",
    "fit_ductility_regression": "regression",
    "ESTIMATOR": "fitting",
    "fit_results": "fitting",
    "read_fits": "fitting",
    "write_fits": "fitting",
    "make_synthetic_results": "synthetic",
}

__all__ = sorted(_NAMES)


#: Modules renamed by role (issue 21): the old attribute still reads the module.
_RENAMED = {"fits": "fitsdocument"}


def __getattr__(name: str) -> Any:
    name = _RENAMED.get(name, name)
    if name in _SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    try:
        module = _NAMES[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)


def __dir__() -> list[str]:
    return sorted({*globals(), *_SUBMODULES, *_NAMES})
