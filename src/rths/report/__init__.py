"""Reports: tables and figures of a study's fits.

``core``
    :func:`build_report` and the tables (fits, exceedance, Table 4).
``distributions``
    figures of the fitted distributions (PDF, Q-Q, failure area).
``runplots``
    figures of one run (Figs. 1-2): histories, hysteresis, delay sweep.
``labels``
    human-readable labels of columns, groups and values.

The names of :mod:`rths.report.core` are re-exported here.
"""

from .core import *  # noqa: F403
from .core import __all__ as __all__
