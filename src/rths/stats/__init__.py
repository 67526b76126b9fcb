"""Statistics: lognormal fits of critical delays, reliability, measured delays.

``core``
    reading results, censored lognormal fits, bootstrap, ductility regression.
``fits``
    the fits document: typed, with its JSON I/O and the selection of groups.
``reliability``
    probability of exceedance and allowable delay from the fits.
``measured``
    delay and ductility demand estimated from a real test's records.

The names of :mod:`rths.stats.core` are available here
(``from rths import stats; stats.fit_results(...)``). They are loaded on first
use: :mod:`~rths.stats.core` imports pandas, which the ``rths`` command does
not load to start, while :mod:`~rths.stats.fits` and
:mod:`~rths.stats.reliability` need only numpy and scipy.
"""

from __future__ import annotations

import importlib
from typing import Any

_SUBMODULES = ("core", "fits", "measured", "reliability")


def __getattr__(name: str) -> Any:
    if name in _SUBMODULES:
        return importlib.import_module(f"{__name__}.{name}")
    core = importlib.import_module(f"{__name__}.core")
    if name == "__all__":
        return [*core.__all__, "select_usable_rows"]
    try:
        return getattr(core, name)
    except AttributeError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None


def __dir__() -> list[str]:
    core = importlib.import_module(f"{__name__}.core")
    return sorted({*globals(), *_SUBMODULES, *core.__all__, "select_usable_rows"})
