"""Statistics: lognormal fits of critical delays, reliability, measured delays.

``core``
    reading results, censored lognormal fits, bootstrap, the fits JSON.
``reliability``
    probability of exceedance and allowable delay from the fits.
``measured``
    delay and ductility demand estimated from a real test's records.

The names of :mod:`rths.stats.core` are re-exported here
(``from rths import stats; stats.fit_results(...)``).
"""

from .core import *  # noqa: F403
from .core import __all__ as _core_all
from .core import select_usable_rows

__all__ = [*_core_all, "select_usable_rows"]
