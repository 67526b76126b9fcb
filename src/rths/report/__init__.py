"""Reports: tables and figures of a study's fits.

``build``
    :func:`build_report`: the report as HTML, Markdown, LaTeX and CSV.
``tables``
    :class:`Table` and :class:`Column`; the fits, exceedance and regression tables.
``table4``
    the paper's Table 4 (:func:`table4`, :func:`table4_table`, :func:`probe_columns`).
``examples``
    figures of one example run of a study (seed Figs. 1, 2, 6).
``distributions``
    figures of the fitted distributions (PDF, Q-Q, failure area).
``runplots``
    figures of one run (Figs. 1-2): histories, hysteresis, delay sweep.
``labels``
    human-readable labels of columns, groups and values.

The public names of ``build``, ``tables`` and ``table4`` are re-exported here.
"""

from .build import FORMATS, Report, build_report
from .table4 import probe_columns, table4, table4_table
from .tables import DEFAULT_DELAYS_S, Column, Table, exceedance_table, fit_table, regression_table

__all__ = [
    "DEFAULT_DELAYS_S",
    "FORMATS",
    "Column",
    "Report",
    "Table",
    "build_report",
    "exceedance_table",
    "fit_table",
    "probe_columns",
    "regression_table",
    "table4",
    "table4_table",
]
