"""Study reports: tables and figures of critical-delay laws as HTML, Markdown, LaTeX, CSV.

:func:`build_report` reads a study's ``results.parquet`` and its fits document
(``fits.json``, see :func:`rths.stats.fit_results`; fitted on the fly when
there is none) and writes into ``DIR/report/``:

* ``report.html``: one self-contained file; figures are embedded as base64
  PNG ``data:`` URIs and the style sheet is inline, so the file can be mailed
  or archived alone;
* ``report.md`` with its figures in ``figures/*.png``;
* every table as ``tables/<name>.csv`` (full-precision numbers, for further
  work) and ``tables/<name>.tex`` (a booktabs ``table`` environment).

Tables (:func:`fit_table`, :func:`exceedance_table`, :func:`regression_table`,
:func:`table4`) hold raw numbers in a DataFrame (the CSV) and a list of
:class:`Column` formatters that render the same numbers for people. Delays are
in s in the fits and in ms in every table and figure (column names say so).

Everything a reader sees is named by :mod:`rths.report.labels` (column and group
names with units, ``"f = 1 Hz, ductility demand 2–4"`` rather than
``natural_frequency=1 ductility_bin=[2, 4)``), numbers by its formatters
(probabilities with 4 decimals and ``"< 0.0001"``), groups are listed in
reading order (:func:`rths.stats.group_sort_key`), and each report is titled
with its study and grouping. The CSV files keep the code's column names and
values, for further work.
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from .. import __version__, stats
from ..errors import RthsInputError
from ..stats import reliability
from ..stats.fits import FitsDocument, GroupEntry
from . import distributions, labels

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

#: Delays of the probability-of-exceedance table, s.
DEFAULT_DELAYS_S = (0.001, 0.002, 0.004, 0.008)
#: Output formats of :func:`build_report`.
FORMATS = ("md", "html", "latex", "csv")

_MS = 1e3
_DASH = labels.DASH  # shown for a missing number; LaTeX gets "--"
_PROBE = re.compile(r"^max_error_pct_at_([0-9]+(?:p[0-9]+)?)ms$")
_MAX_GROUP_FIGURES = 30  # beyond this a report becomes a picture book; say so instead


# --------------------------------------------------------------------------- #
# Tables
# --------------------------------------------------------------------------- #
@dataclass
class Column:
    """A displayed column: header (text and LaTeX) and a formatter of a data row.

    Attributes
    ----------
    label : str
        Header for Markdown and HTML (Unicode allowed).
    tex : str
        Header for LaTeX (already LaTeX; not escaped).
    fmt : callable
        ``fmt(row) -> str`` for a row (Series) of the table's data.
    align : str
        ``"l"`` or ``"r"``.
    """

    label: str
    tex: str
    fmt: Callable[[pd.Series], str]
    align: str = "r"


@dataclass
class Table:
    """A report table: raw data (written as CSV) and how to display it.

    Attributes
    ----------
    name : str
        File stem (``tables/<name>.csv``, ``.tex``) and LaTeX label.
    title : str
        Caption.
    data : DataFrame
        The numbers, one row per displayed row.
    columns : list of Column
        Displayed columns.
    note : str
        Text printed under the table (how numbers were computed).
    block : str, optional
        Data column whose changes start a new block (a rule in LaTeX).
    """

    name: str
    title: str
    data: pd.DataFrame
    columns: list[Column]
    note: str = ""
    block: str | None = None

    def cells(self) -> list[list[str]]:
        """Displayed cell texts, row by row."""
        return [[c.fmt(row) for c in self.columns] for _, row in self.data.iterrows()]

    def to_markdown(self) -> str:
        """A pipe table (GitHub-flavoured Markdown)."""

        def esc(s: str) -> str:
            return s.replace("|", "\\|")

        head = "| " + " | ".join(esc(c.label) for c in self.columns) + " |"
        rule = "|" + "|".join(":---" if c.align == "l" else "---:" for c in self.columns) + "|"
        body = ["| " + " | ".join(esc(x) for x in r) + " |" for r in self.cells()]
        return "\n".join([head, rule, *body])

    def to_html(self) -> str:
        """An ``<h3>`` title and the HTML ``<table>``."""
        # The title is a heading, not a <caption>: a caption is as wide as its
        # table, so narrow tables would wrap their titles over several lines.
        out = [f'<h3 id="{html.escape(self.name)}">{html.escape(self.title)}</h3>', "<table>"]
        out.append(
            "<thead><tr>"
            + "".join(f'<th class="{c.align}">{html.escape(c.label)}</th>' for c in self.columns)
            + "</tr></thead><tbody>"
        )
        prev = None
        for (_, row), cells in zip(self.data.iterrows(), self.cells(), strict=True):
            cls = ""
            if self.block is not None:
                cur = row[self.block]
                if prev is not None and cur != prev:
                    cls = ' class="block"'
                prev = cur
            out.append(
                f"<tr{cls}>"
                + "".join(
                    f'<td class="{c.align}">{html.escape(x)}</td>'
                    for c, x in zip(self.columns, cells, strict=True)
                )
                + "</tr>"
            )
        out.append("</tbody></table>")
        return "\n".join(out)

    def to_latex(self) -> str:
        """A ``table`` environment with a booktabs ``tabular``."""
        spec = "".join(c.align for c in self.columns)
        lines = [
            "% rths report table; needs \\usepackage{booktabs}",
            "\\begin{table}[htbp]",
            "\\centering",
            f"\\caption{{{tex_escape(self.title)}}}",
            f"\\label{{tab:{self.name}}}",
            f"\\begin{{tabular}}{{{spec}}}",
            "\\toprule",
            " & ".join(c.tex for c in self.columns) + " \\\\",
            "\\midrule",
        ]
        prev = None
        for (_, row), cells in zip(self.data.iterrows(), self.cells(), strict=True):
            if self.block is not None:
                cur = row[self.block]
                if prev is not None and cur != prev:
                    lines.append("\\midrule")
                prev = cur
            lines.append(" & ".join(tex_escape(x) for x in cells) + " \\\\")
        lines += ["\\bottomrule", "\\end{tabular}"]
        if self.note:
            lines.append(f"\\par\\smallskip{{\\footnotesize {tex_escape(self.note)}}}")
        lines.append("\\end{table}")
        return "\n".join(lines) + "\n"


_TEX_MAP = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "$": r"\$",
    "#": r"\#",
    "_": r"\_",
    "{": r"\{",
    "}": r"\}",
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "<": r"$<$",  # in OT1 text mode < and > print as inverted punctuation
    ">": r"$>$",
    "≥": r"$\geq$",
    "≤": r"$\leq$",
    "μ": r"$\mu$",
    "σ": r"$\sigma$",
    "τ": r"$\tau$",
    "Φ": r"$\Phi$",
    "ζ": r"$\zeta$",
    "ε": r"$\varepsilon$",
    "Δ": r"$\Delta$",
    "×": r"$\times$",
    "−": r"$-$",
    "–": "--",
}


def tex_escape(text: str) -> str:
    """Escape text for LaTeX (special characters and the Greek letters used here)."""
    return "".join(_TEX_MAP.get(ch, ch) for ch in str(text))


def _num(x: Any, spec: str | None = None) -> str:
    """A number for people: ``spec`` (fixed decimals, e.g. ``".4f"`` for μ) or 3 significant digits."""
    if spec is None:
        return labels.format_value(x, sig=3)
    if x is None:
        return _DASH
    try:
        v = float(x)
    except (TypeError, ValueError):
        return str(x)
    return _DASH if not math.isfinite(v) else format(v, spec)


def _ms_key(d_s: float) -> str:
    """``0.0025`` -> ``"2p5"``: a delay in ms as a plain identifier (as probe columns)."""
    return f"{d_s * _MS:g}".replace(".", "p").replace("-", "m")


def _group_columns(groups: Sequence[GroupEntry]) -> list[str]:
    cols: list[str] = []
    for g in groups:
        for k in g.group:
            if k not in cols:
                cols.append(k)
    return cols


def _group_display_columns(cols: list[str]) -> list[Column]:
    """Group-key columns, headed with name and unit; a group that pools over a column shows "all"."""
    if not cols:
        return [Column("group", "group", lambda r: "all runs", "l")]
    out = []
    for c in cols:
        head = labels.column_label(c)
        out.append(
            Column(
                head,
                tex_escape(head),
                lambda r, c=c: labels.cell_text(c, r[c]) if bool(r[f"_has_{c}"]) else "all",
                "l",
            )
        )
    return out


def _group_frame(groups: Sequence[GroupEntry], cols: list[str]) -> pd.DataFrame:
    recs = []
    for g in groups:
        rec: dict[str, Any] = {"group": g.label}
        for c in cols:
            rec[c] = g.group.get(c)
            rec[f"_has_{c}"] = c in g.group
        recs.append(rec)
    return pd.DataFrame(recs, columns=["group", *cols, *[f"_has_{c}" for c in cols]])


def _csv_frame(t: Table) -> pd.DataFrame:
    """The data written as CSV: without the helper columns."""
    return t.data[[c for c in t.data.columns if not str(c).startswith("_")]]


def fit_table(doc: FitsDocument | dict[str, Any]) -> Table:
    """Table of the lognormal fits of every group of a fits document.

    Columns: the group columns, ``n``, ``n_censored``, ``n_clusters``, ``mu``,
    ``sigma``, ``median_ms`` (``exp(mu)`` in ms), ``median_ci_low_ms`` /
    ``median_ci_high_ms`` (the bootstrap CI of the median) and ``gof_pvalue``
    (NaN where not available, e.g. censored groups).

    Parameters
    ----------
    doc : FitsDocument or dict
        A fits document (:func:`rths.stats.fit_results`).
    """
    doc = FitsDocument.coerce(doc)
    groups = doc.for_target(doc.target_pct)
    cols = _group_columns(groups)
    df = _group_frame(groups, cols)
    conf = math.nan
    for name in ("n", "n_censored", "n_clusters"):
        df[name] = [int(getattr(g, name) or 0) for g in groups]
    df["mu"] = [float(g.mu) for g in groups]
    df["sigma"] = [float(g.sigma) for g in groups]
    df["median_ms"] = [float(g.median_s or math.exp(g.mu)) * _MS for g in groups]
    lo, hi = [], []
    for g in groups:
        ci = g.ci or {}
        m = ci.get("median_s") or [None, None]
        lo.append(math.nan if m[0] is None else float(m[0]) * _MS)
        hi.append(math.nan if m[1] is None else float(m[1]) * _MS)
        if ci.get("confidence_level") is not None:
            conf = float(ci["confidence_level"])
    df["median_ci_low_ms"] = lo
    df["median_ci_high_ms"] = hi
    df["gof_pvalue"] = [float((g.gof or {}).get("pvalue", math.nan)) for g in groups]
    ctext = f"{conf:.0%}" if math.isfinite(conf) else ""

    def ci_text(r: pd.Series) -> str:
        if not math.isfinite(r["median_ci_low_ms"]):
            return _DASH
        return f"[{_num(r['median_ci_low_ms'])}, {_num(r['median_ci_high_ms'])}]"

    columns = _group_display_columns(cols) + [
        Column("n", "$n$", lambda r: str(int(r["n"]))),
        Column("n censored", "$n_\\mathrm{cens}$", lambda r: str(int(r["n_censored"]))),
        Column("μ", "$\\mu$", lambda r: _num(r["mu"], ".4f")),
        Column("σ", "$\\sigma$", lambda r: _num(r["sigma"], ".3f")),
        Column("median τc [ms]", "median $\\tau_c$ [ms]", lambda r: _num(r["median_ms"])),
        Column(
            f"{ctext} CI of the median [ms]".strip(),
            f"{tex_escape(ctext)} CI of the median [ms]",
            ci_text,
        ),
        Column(
            "GoF p-value", "GoF $p$-value", lambda r: labels.format_probability(r["gof_pvalue"])
        ),
    ]
    gof = next((g.gof["test"] for g in groups if g.gof), None)
    note = (
        "μ, σ: mean and standard deviation of ln(τc / 1 s), maximum likelihood "
        "(censored runs through the survival function); median = exp(μ). "
        + (f"CI: cluster bootstrap over records ({ctext}). " if ctext else "")
        + (f"GoF: {gof}." if gof else "")
    )
    return Table(
        "fits",
        f"Lognormal fits of critical delays (MAX error {doc.target_pct:g} %)",
        df,
        columns,
        note=note.strip(),
    )


def exceedance_table(
    doc: FitsDocument | dict[str, Any], delays_s: Sequence[float] = DEFAULT_DELAYS_S
) -> Table:
    """Probability of exceedance ``Phi((ln d - mu) / sigma)`` per group and delay.

    Data columns: the group columns, ``mu``, ``sigma`` and ``p_exceed_<d>ms``
    for each delay (``2p5`` for 2.5 ms), computed with
    :func:`rths.stats.reliability.probability_of_exceedance`.

    Parameters
    ----------
    doc : FitsDocument or dict
        A fits document.
    delays_s : sequence of float
        Actuator delays d, s.
    """
    doc = FitsDocument.coerce(doc)
    delays = [float(d) for d in delays_s]
    if not delays or any(not d > 0 for d in delays):
        raise RthsInputError(f"delays must be > 0 s, got {list(delays_s)}")
    groups = doc.for_target(doc.target_pct)
    cols = _group_columns(groups)
    df = _group_frame(groups, cols)
    df["mu"] = [float(g.mu) for g in groups]
    df["sigma"] = [float(g.sigma) for g in groups]
    columns = _group_display_columns(cols) + [
        Column("μ", "$\\mu$", lambda r: _num(r["mu"], ".4f")),
        Column("σ", "$\\sigma$", lambda r: _num(r["sigma"], ".3f")),
    ]
    how = set()
    for d in delays:
        key = f"p_exceed_{_ms_key(d)}ms"
        df[key] = reliability.probability_of_exceedance(
            d, df["mu"].to_numpy(), df["sigma"].to_numpy()
        )
        bounds = [reliability.probability_bounds(g, d) for g in groups]
        df[f"{key}_lo"] = [np.nan if b is None else b[0] for b, _ in bounds]
        df[f"{key}_hi"] = [np.nan if b is None else b[1] for b, _ in bounds]
        how |= {h for _, h in bounds if h}
        columns.append(
            Column(
                f"P(d = {d * _MS:g} ms)",
                f"$P$($d$ = {d * _MS:g} ms)",
                lambda r, k=key: _p_with_bounds(r[k], r[f"{k}_lo"], r[f"{k}_hi"]),
            )
        )
    level = next((g.ci["confidence_level"] for g in groups if g.ci), None)
    note = "P(MAX error > target | d) = P(τc < d) = Φ((ln d − μ) / σ), d in s."
    if how:
        note += (
            f" In brackets: {100 * (level or 0.95):g} % bounds from the {' or '.join(sorted(how))}."
        )
    return Table(
        "exceedance",
        f"Probability that the MAX error exceeds {doc.target_pct:g} % at actuator delay d",
        df,
        columns,
        note=note,
    )


def _p_with_bounds(p: Any, lo: Any, hi: Any) -> str:
    text = _p_text(p)
    if lo is None or hi is None or not (math.isfinite(float(lo)) and math.isfinite(float(hi))):
        return text
    return f"{text} [{_p_text(lo)}, {_p_text(hi)}]"


def _p_text(p: Any) -> str:
    # One format for every probability of a report: 4 decimals, "< 0.0001" below.
    return labels.format_probability(p)


def regression_table(doc: FitsDocument | dict[str, Any]) -> Table | None:
    """Coefficients of the ductility regression (None if the document has none)."""
    reg = FitsDocument.coerce(doc).ductility_regression
    if reg is None:
        return None
    ci = (reg.ci or {}).get("coefficients") or {}
    recs = []
    for name, v in reg.coefficients.items():
        lo, hi = ci.get(name, [None, None])
        recs.append(
            {
                "parameter": name,
                "estimate": float(v),
                "ci_low": math.nan if lo is None else float(lo),
                "ci_high": math.nan if hi is None else float(hi),
            }
        )
    slo, shi = (reg.ci or {}).get("sigma") or [None, None]
    recs.append(
        {
            "parameter": "sigma",
            "estimate": float(reg.sigma),
            "ci_low": math.nan if slo is None else float(slo),
            "ci_high": math.nan if shi is None else float(shi),
        }
    )
    df = pd.DataFrame(recs)
    conf = (reg.ci or {}).get("confidence_level")
    ctext = f"{conf:.0%} CI" if conf else "CI"

    def ci_text(r: pd.Series) -> str:
        if not math.isfinite(r["ci_low"]):
            return _DASH
        return f"[{r['ci_low']:.4f}, {r['ci_high']:.4f}]"

    cols = [
        Column(
            "parameter",
            "parameter",
            lambda r: _REGRESSION_NAMES.get(r["parameter"], r["parameter"]),
            "l",
        ),
        Column("estimate", "estimate", lambda r: _num(r["estimate"], ".4f")),
        Column(ctext, tex_escape(ctext), ci_text),
    ]
    rng = reg.ductility_range or [math.nan, math.nan]
    terms = " + ".join(
        f"{_REGRESSION_SYMBOLS.get(c, c)} {_REGRESSION_COVARIATES.get(c, c)}"
        for c in reg.coefficients
        if c != "intercept"
    )
    model = f"ln(τc / 1 s) = b0 + {terms} + σ ε" if terms else str(reg.model or "")
    sigma_model = reg.sigma_model
    return Table(
        "ductility_regression",
        "Regression of ln(critical delay) on ln(ductility demand)",
        df,
        cols,
        note=f"{model}, ε standard normal; right-censored runs through the survival function "
        f"(Tobit maximum likelihood); σ {sigma_model}; "
        f"n = {reg.n} runs, ductility demand D {_num(rng[0])} to {_num(rng[1])}.",
    )


#: Displayed names of the regression's coefficients (the CSV keeps the code's names).
_REGRESSION_NAMES = {
    "intercept": "b0 (intercept)",
    "ln_ductility": "b1 (slope on ln D)",
    "ln_natural_frequency": "b2 (slope on ln f)",
    "sigma": "σ (scatter of ln τc)",
}
_REGRESSION_SYMBOLS = {"ln_ductility": "b1", "ln_natural_frequency": "b2"}
_REGRESSION_COVARIATES = {"ln_ductility": "ln D", "ln_natural_frequency": "ln(f / 1 Hz)"}


def probe_columns(columns: Sequence[str]) -> dict[float, str]:
    """Probe columns ``max_error_pct_at_<N>ms`` of a results table, by delay in s.

    ``<N>`` is the delay in ms with ``p`` for a decimal point
    (``max_error_pct_at_2p5ms`` is 2.5 ms), as :func:`rths.batch.study.probe_column`
    writes them.
    """
    out: dict[float, str] = {}
    for c in columns:
        m = _PROBE.match(str(c))
        if m:
            out[float(m.group(1).replace("p", ".")) / _MS] = str(c)
    return dict(sorted(out.items()))


def _scale_label(s: float) -> str:
    return f"scale_{s:g}"


def table4(
    rows_df: pd.DataFrame, fits_doc: FitsDocument | dict[str, Any], delays_s: Sequence[float]
) -> pd.DataFrame:
    """Table-4-style summary per ground-motion scale: ductility, P(exceedance), MAX error.

    For every value ``s`` of the ``scale`` column and every delay ``d``:

    * ductility demand ``D(s, d)``: median over the runs at scale ``s`` of the
      ductility of the run *with delay d* (probe column ``ductility_at_<d>ms``),
      the ductility a laboratory observes after its test, as the seed's Table 4
      gives it; results without that column fall back to the exact run's
      ``ductility`` (``attrs["ductility_source"]`` says which). The median,
      because ductility demands over a suite are skewed, and it is what the
      lognormal regression is centred on;
    * probability of exceedance ``Phi((ln d - mu(D)) / sigma(D))`` with
      ``mu(D)``, ``sigma(D)`` from the fits' ductility regression (at the
      median natural frequency of the scale if the regression has a frequency
      term) when the document has one, else from the pooled group (then the
      same for all scales): :func:`rths.stats.reliability.ductility_law`;
    * MAX error: median over the runs at scale ``s`` of the probe column
      ``max_error_pct_at_<d>ms`` (NaN if the results have no such column).

    Only rows with ``status == "ok"`` (when there is a status column) and, if
    there is a ``target_pct`` column, of the fits' target are used, so a run is
    counted once even if the results list it once per target.

    Parameters
    ----------
    rows_df : DataFrame
        Results rows with ``scale``, ``ductility`` and probe columns.
    fits_doc : FitsDocument or dict
        A fits document (:func:`rths.stats.fit_results`).
    delays_s : sequence of float
        Delays d, s (> 0).

    Returns
    -------
    DataFrame
        Columns ``delay_ms``, ``quantity`` (``"ductility demand"``,
        ``"probability of exceedance"``, ``"MAX error [%]"``) and one column
        ``scale_<s>`` per scale (ascending); three rows per delay. ``attrs``
        holds ``p_source`` (``"ductility_regression"`` or ``"pooled group"``),
        ``ductility_source`` (``"delayed run"`` or ``"exact run"``),
        ``target_pct`` and ``scales``.

    Raises
    ------
    RthsInputError
        Without a ``scale`` or ``ductility`` column, with no usable row, or a
        delay <= 0.
    """
    for col in ("scale", "ductility"):
        if col not in rows_df.columns:
            raise RthsInputError(f"results have no '{col}' column for the per-scale table")
    delays = [float(d) for d in delays_s]
    if not delays or any(not d > 0 for d in delays):
        raise RthsInputError(f"delays must be > 0 s, got {list(delays_s)}")
    fits_doc = FitsDocument.coerce(fits_doc)
    df = rows_df
    if "status" in df.columns:
        df = df.loc[df["status"].astype(str).eq("ok")]
    target = fits_doc.target_pct
    if target is not None and "target_pct" in df.columns:
        df = df.loc[np.isclose(pd.to_numeric(df["target_pct"], errors="coerce"), float(target))]
    scale = pd.to_numeric(df["scale"], errors="coerce")
    df = df.loc[scale.notna()]
    if df.empty:
        raise RthsInputError("no usable rows with a scale for the per-scale table")
    scales = sorted(float(s) for s in pd.unique(pd.to_numeric(df["scale"])))
    probes = probe_columns(df.columns)
    law = reliability.ductility_law(fits_doc)
    by_scale = {s: df.loc[np.isclose(pd.to_numeric(df["scale"]), s)] for s in scales}

    def median_ductility(sub: pd.DataFrame, column: str) -> float:
        dd = pd.to_numeric(sub[column], errors="coerce")
        dd = dd[dd > 0]
        return float(dd.median()) if dd.size else math.nan

    def median_frequency(sub: pd.DataFrame) -> float | None:
        if not law.uses_frequency:
            return None
        return float(pd.to_numeric(sub["natural_frequency"], errors="coerce").median())

    recs = []
    delayed_ductility = True
    for d in delays:
        col = probes.get(next((p for p in probes if math.isclose(p, d, rel_tol=1e-9)), -1.0))
        # the ductility of the run with this delay (what a laboratory observes), as the
        # seed's Table 4 gives it; results without it fall back to the exact run's
        dcol = None if col is None else col.replace("max_error_pct_at_", "ductility_at_")
        if dcol not in df.columns or pd.to_numeric(df[dcol], errors="coerce").notna().sum() == 0:
            dcol, delayed_ductility = "ductility", False
        r_d: dict[str, Any] = {"delay_ms": d * _MS, "quantity": "ductility demand"}
        r_p: dict[str, Any] = {"delay_ms": d * _MS, "quantity": "probability of exceedance"}
        r_e: dict[str, Any] = {"delay_ms": d * _MS, "quantity": "MAX error [%]"}
        for s in scales:
            key = _scale_label(s)
            sub = by_scale[s]
            r_d[key] = median_ductility(sub, dcol)
            r_p[key] = law.probability(d, r_d[key], median_frequency(sub))
            if col is None:
                r_e[key] = math.nan
            else:
                e = pd.to_numeric(sub[col], errors="coerce").dropna()
                r_e[key] = float(e.median()) if e.size else math.nan
        recs += [r_d, r_p, r_e]
    out = pd.DataFrame(recs, columns=["delay_ms", "quantity", *map(_scale_label, scales)])
    out.attrs.update(
        p_source=law.source,
        ductility_source="delayed run" if delayed_ductility else "exact run",
        target_pct=target,
        scales=scales,
    )
    return out


def table4_table(t4: pd.DataFrame) -> Table:
    """The displayed form of :func:`table4`'s result (one block per delay)."""
    scales = t4.attrs.get("scales") or [
        float(c[len("scale_") :]) for c in t4.columns if str(c).startswith("scale_")
    ]
    tgt = t4.attrs.get("target_pct")
    tgt_txt = f"{tgt:g} %" if tgt is not None else "target"
    names = {
        "ductility demand": "ductility demand D [-]",
        "probability of exceedance": f"P(MAX error > {tgt_txt})",
        "MAX error [%]": "MAX error [%]",
    }

    def val(r: pd.Series, key: str) -> str:
        if r["quantity"] == "probability of exceedance":
            return _p_text(r[key])
        return _num(r[key])

    def first_of_block(r: pd.Series) -> str:
        return f"{r['delay_ms']:g}" if r["quantity"] == "ductility demand" else ""

    def scale_column(s: float) -> Column:
        key = _scale_label(s)
        return Column(f"records × {s:g}", f"records $\\times$ {s:g}", lambda r: val(r, key))

    cols = [
        Column("actuator delay d [ms]", "actuator delay $d$ [ms]", first_of_block, "l"),
        Column("quantity", "quantity", lambda r: names[r["quantity"]], "l"),
        *[scale_column(s) for s in scales],
    ]
    src = t4.attrs.get("p_source", "")
    duct_txt = (
        "the runs with delay d"
        if t4.attrs.get("ductility_source", "delayed run") == "delayed run"
        else "the exact (zero-delay) runs"
    )
    note = (
        f"Per ground-motion scale: median ductility demand of {duct_txt}, P from "
        + (
            "the ductility regression at that ductility (μ(D), σ(D))"
            if src == "ductility_regression"
            else "the pooled lognormal fit"
        )
        + ", and the median MAX error of the runs at delay d (probe columns). "
        "Records × s: every record scaled by s."
    )
    return Table(
        "table4",
        "Ductility demand, probability of exceedance and MAX error by ground-motion scale",
        t4,
        cols,
        note=note,
        block="delay_ms",
    )


# --------------------------------------------------------------------------- #
# The report
# --------------------------------------------------------------------------- #
@dataclass
class _Fig:
    name: str
    caption: str
    png: bytes


@dataclass
class Report:
    """What :func:`build_report` wrote.

    Attributes
    ----------
    out_dir : Path
        ``DIR/report``.
    files : list of Path
        Every file written.
    tables : dict
        Table name -> :class:`Table`.
    fits_source : str
        Where the fits came from (a file, or "fitted on the fly").
    notes : list of str
        Remarks also printed in the report.
    """

    out_dir: Path
    files: list[Path] = field(default_factory=list)
    tables: dict[str, Table] = field(default_factory=dict)
    fits_source: str = ""
    notes: list[str] = field(default_factory=list)


def _parse_formats(formats: Sequence[str] | str | None) -> list[str]:
    if formats is None:
        return list(FORMATS)
    items = formats.split(",") if isinstance(formats, str) else list(formats)
    out = [f.strip().lower() for f in items if f.strip()]
    out = ["latex" if f in ("tex",) else ("md" if f == "markdown" else f) for f in out]
    bad = [f for f in out if f not in FORMATS]
    if bad or not out:
        raise RthsInputError(
            f"unknown report format(s) {', '.join(bad) or '(none)'}; choose from {', '.join(FORMATS)}"
        )
    return list(dict.fromkeys(out))


def _group_mask(rows: pd.DataFrame, group: dict[str, Any]) -> np.ndarray:
    """Rows belonging to a fit group (values as stored in the fits JSON)."""
    mask = np.ones(len(rows), dtype=bool)
    for k, v in group.items():
        col = rows[k]
        if v is None:
            mask &= col.isna().to_numpy()
        elif isinstance(v, bool):
            mask &= col.astype(bool).to_numpy() == v
        elif isinstance(v, (int, float)):
            x = pd.to_numeric(col, errors="coerce").to_numpy(dtype=float)
            mask &= np.isclose(x, float(v), rtol=1e-9, atol=1e-12)
        else:
            mask &= col.astype(str).to_numpy() == str(v)
    return mask


def _slug(text: str) -> str:
    s = re.sub(r"[^A-Za-z0-9.]+", "-", text).strip("-")
    return s or "all"


def _check_by(by: Sequence[str], columns: Sequence[str], bins: Sequence[float] | None) -> None:
    for b in by:
        if b == "ductility_bin":
            if bins is None:
                raise RthsInputError(
                    "grouping by ductility_bin needs ductility bin edges (--ductility-bins)"
                )
            if "ductility" not in columns:
                raise RthsInputError("results have no 'ductility' column for ductility bins")
        elif b not in columns:
            raise RthsInputError(
                f"cannot group by {b!r}: no such column in results.parquet (columns: "
                + ", ".join(map(str, columns))
                + ")"
            )


def _obtain_fits(
    rows: pd.DataFrame,
    excluded: dict[str, int],
    results_file: Path,
    fits_path: Path | None,
    by: Sequence[str] | None,
    bins: Sequence[float] | None,
    target_pct: float | None,
    n_resamples: int,
    seed: int,
) -> tuple[FitsDocument, str, list[str]]:
    """The fits document: the given or study's fits.json, else fitted now."""
    notes: list[str] = []
    default = results_file.parent / "fits.json"
    path = fits_path if fits_path is not None else (default if default.is_file() else None)
    if path is not None:
        doc = stats.read_fits(path)
        doc_by = list(doc.by or [])
        wants_refit = by is not None and set(by) != set(doc_by)
        if target_pct is not None and not math.isclose(float(doc.target_pct), target_pct):
            raise RthsInputError(f"{path} is for target {doc.target_pct:g} %, not {target_pct:g} %")
        if not wants_refit:
            return doc, str(path), notes
        notes.append(
            f"{path.name} is grouped by {', '.join(doc_by) or 'nothing'}; "
            f"fitted by {', '.join(by) or 'nothing'} for this report instead"
        )
        bins = bins if bins is not None else doc.ductility_bins
        target_pct = float(doc.target_pct) if target_pct is None else target_pct
    by = list(by or [])
    plain = [b for b in by if b != "ductility_bin"]
    if "ductility_bin" in by and bins is None:
        raise RthsInputError(
            "grouping by ductility_bin needs ductility bin edges (--ductility-bins)"
        )
    doc = stats.fit_results(
        rows,
        by=plain,
        ductility_bins=bins,
        target_pct=target_pct,
        n_resamples=n_resamples,
        regression="ductility",
        seed=seed,
        source=str(results_file.resolve()),
        excluded=excluded,
    )
    return doc, "fitted on the fly (written to report/fits.json)", notes


def _comparison_columns(doc: FitsDocument, rows: pd.DataFrame) -> list[str]:
    cols = [c for c in doc.by or [] if c != "ductility_bin"]
    if not cols:
        # Nothing grouped: still compare the usual study dimensions that vary.
        cols = [c for c in ("preset", "natural_frequency") if c in rows and rows[c].nunique() > 1]
    if doc.ductility_bins and "ductility" in rows:
        cols.append("ductility_bin")
    return cols


def _comparison_curves(
    doc: FitsDocument, rows: pd.DataFrame, col: str
) -> tuple[list[tuple[Any, float, float]], str]:
    """(value, mu, sigma) per value of ``col``: from the document, else a plain MLE."""
    own = doc.groups_by(col)
    if own:
        return [(v, float(g.mu), float(g.sigma)) for v, g in own.items()], "fits"
    work = rows
    if col == "ductility_bin":
        work = rows.assign(
            ductility_bin=stats.ductility_bin_labels(rows["ductility"], doc.ductility_bins).values
        )
    out = []
    for v, sub in work.groupby(col, sort=True, dropna=True):
        try:
            m, s = stats.fit_lognormal(sub["critical_delay_s"], sub["censored"])
        except RthsInputError:
            continue  # e.g. all censored: no curve, the fit table lists why
        out.append((v, m, s))
    return out, "maximum likelihood for this figure"


def _area_delay(mu: float, sigma: float, delays: Sequence[float]) -> float:
    # The table delay whose P is nearest 10 % (in log-odds) gives a visible but
    # not dominant shaded area; that is the figure's point.
    def score(d: float) -> float:
        p = min(max(reliability.probability_of_exceedance(d, mu, sigma), 1e-12), 1 - 1e-12)
        return abs(math.log(p / (1 - p)) - math.log(0.1 / 0.9))

    return min(delays, key=score)


def build_report(
    results_dir: str | Path,
    *,
    formats: Sequence[str] | str | None = None,
    fits_path: str | Path | None = None,
    by: Sequence[str] | None = None,
    ductility_bins: Sequence[float] | None = None,
    target_pct: float | None = None,
    delays_s: Sequence[float] = DEFAULT_DELAYS_S,
    n_resamples: int = 2000,
    seed: int = 0,
) -> Report:
    """Write the report of a study directory into ``DIR/report/``.

    Parameters
    ----------
    results_dir : str or Path
        Study directory with ``results.parquet`` (or the parquet file itself).
    formats : sequence of str or str, optional
        Any of ``md``, ``html``, ``latex``, ``csv`` (default all).
    fits_path : str or Path, optional
        Fits JSON to use; default ``DIR/fits.json`` if it exists, else the
        fits are computed here (:func:`rths.stats.fit_results`, with the
        ductility regression) and written to ``DIR/report/fits.json``.
    by : sequence of str, optional
        Grouping columns. If the fits file is grouped differently, the study
        is re-fitted with these for the report (and a note says so).
    ductility_bins : sequence of float, optional
        Ductility bin edges for fits computed here.
    target_pct : float, optional
        MAX-error target, % (needed if the results hold several).
    delays_s : sequence of float
        Delays of the probability-of-exceedance table, s.
    n_resamples : int
        Bootstrap resamples for fits computed here.
    seed : int
        Seed for fits computed here.

    Returns
    -------
    Report

    Raises
    ------
    RthsInputError
        Missing directory or results, results without critical delays, an
        unknown grouping column, a bad fits file, or an unknown format.
    """
    fmts = _parse_formats(formats)
    src = Path(results_dir)
    if not src.exists():
        raise RthsInputError(f"study directory not found: {src}")
    results_file = src / "results.parquet" if src.is_dir() else src
    rows, excluded = stats.load_results(results_file)
    bins = list(ductility_bins) if ductility_bins is not None else None
    if by is not None:
        doc_bins = None
        fp = Path(fits_path) if fits_path is not None else results_file.parent / "fits.json"
        if bins is None and fp.is_file():
            doc_bins = stats.read_fits(fp).ductility_bins
        _check_by(by, list(rows.columns), bins if bins is not None else doc_bins)
    doc, fits_source, notes = _obtain_fits(
        rows,
        excluded,
        results_file,
        Path(fits_path) if fits_path is not None else None,
        by,
        bins,
        target_pct,
        n_resamples,
        seed,
    )
    target = float(doc.target_pct)
    rows = rows.loc[np.isclose(rows["target_pct"].to_numpy(dtype=float), target)]
    if doc.ductility_bins and "ductility" in rows:
        rows = rows.assign(
            ductility_bin=stats.ductility_bin_labels(rows["ductility"], doc.ductility_bins).values
        )

    out = results_file.parent / "report"
    out.mkdir(parents=True, exist_ok=True)
    rep = Report(out_dir=out, fits_source=fits_source, notes=list(notes))
    if fits_source.startswith("fitted"):
        rep.files.append(doc.write(out / "fits.json"))

    # ---- tables
    tables = [fit_table(doc), exceedance_table(doc, delays_s)]
    rt = regression_table(doc)
    if rt is not None:
        tables.append(rt)
    raw = pd.read_parquet(results_file)
    probes = probe_columns(raw.columns)
    t4_reason = None
    if "scale" not in raw.columns or pd.to_numeric(raw["scale"], errors="coerce").nunique() < 2:
        t4_reason = "a single ground-motion scale"
    elif not probes:
        t4_reason = "no probe columns max_error_pct_at_<N>ms"
    else:
        tables.append(table4_table(table4(raw, doc, list(probes))))
    if t4_reason:
        rep.notes.append(f"no per-scale table (Table 4): the results have {t4_reason}")
    rep.tables = {t.name: t for t in tables}

    # ---- figures (only drawn for the formats that show them: drawing dominates the run time)
    figs: list[_Fig] = []
    groups = doc.for_target(doc.target_pct)
    study = _study_name(results_file, raw)
    draw = "md" in fmts or "html" in fmts
    for k, g in enumerate(groups[:_MAX_GROUP_FIGURES] if draw else []):
        sub = rows.loc[_group_mask(rows, g.group)]
        if sub.empty:
            continue
        label = g.label  # file names stay as before
        title = labels.group_label(g.group)
        fig = distributions.distribution_figure(
            sub["critical_delay_s"],
            sub["censored"],
            float(g.mu),
            float(g.sigma),
            target_pct=target,
            title=f"{study}: {title}",
        )
        figs.append(
            _Fig(
                f"distribution_{k:02d}_{_slug(label)}",
                f"Critical delays of {_runs_of(g.group)}: histogram with the fitted "
                "lognormal pdf, "
                "and normal Q-Q plot of ln τc (points on the 1:1 line agree with the fit).",
                distributions.figure_png(fig),
            )
        )
    if len(groups) > _MAX_GROUP_FIGURES:
        rep.notes.append(
            f"distribution figures drawn for the first {_MAX_GROUP_FIGURES} of {len(groups)} groups"
        )
    pooled = doc.pooled() or groups[0]
    figs += _summary_figures(doc, rows, pooled, target, delays_s, study) if draw else []
    if draw:
        example, note = _example_run_figures(results_file.parent, rows, float(pooled.mu), target)
        figs += example
        if note:
            rep.notes.append(note)
    return _write(rep, fmts, tables, figs, doc, results_file, rows, excluded, study)


def _example_run_figures(
    study_dir: Path, rows: pd.DataFrame, mu: float, target: float
) -> tuple[list[_Fig], str | None]:
    """Seed Figs. 1, 2 and 6 for the task whose critical delay is nearest the median.

    The task is rebuilt from the study file the run copied into the study
    directory and re-run with the native engine: histories are never stored
    by a study (memory stays flat), so the example is recomputed here.
    """
    from ..batch.study import load_study
    from ..simulation.criticaldelay import max_error_curve
    from .runplots import delay_sweep_figure, run_figure

    study_file = study_dir / "study.toml"
    ok = rows.loc[~rows["censored"].astype(bool)] if "censored" in rows else rows
    if not study_file.is_file() or ok.empty or "task_id" not in ok:
        return [], "no example-run figures (Figs. 1, 2, 6): no study file or no uncensored task"
    pick = ok.iloc[int(np.argmin(np.abs(np.log(ok["critical_delay_s"].to_numpy(float)) - mu)))]
    try:
        tasks = {t.task_id: t for t in load_study(study_file).tasks(engine="native")}
        task = tasks[str(pick["task_id"])]
        # the task's own run (structure, specimen with its overrides, scaling)
        loaded, motion = task.load_motion()
        prepared = task.prepare(motion=motion)
    except (RthsInputError, KeyError, OSError) as exc:
        return [], f"no example-run figures (Figs. 1, 2, 6): the task cannot be rebuilt ({exc})"
    tau_c = float(pick["critical_delay_s"])
    actuator = task.actuator.actuator()
    summary, raw = prepared.run(replace(actuator, delay=tau_c), record=True)
    history = prepared.history_table(raw)
    record = labels.motion_label(loaded.metadata, task.motion.spec)
    if task.fema_normalize:
        record += ", FEMA P695 normalised"
    if task.scale_to_pga_g is not None:
        record += f", scaled to PGA {labels.format_value(task.scale_to_pga_g)} g"
    elif task.scale is not None and task.scale != 1.0:
        record += f", × {labels.format_value(task.scale)}"
    structure = ", ".join(
        [
            labels.value_label("natural_frequency", task.natural_frequency),
            labels.value_label("damping_ratio", task.damping_ratio),
            labels.value_label("preset", task.preset),
        ]
    )
    what = f"{record}\n{structure}, actuator delay {tau_c * _MS:.3g} ms (critical delay)"
    figs = [
        _Fig(
            "example_run",
            f"Example task nearest the median critical delay ({what.replace(chr(10), '; ')}): "
            "exact vs delayed "
            f"displacement at the critical delay (MAX error {summary.max_error_pct:.1f} %, "
            "seed Fig. 1) and the specimen's hysteresis (Fig. 2).",
            distributions.figure_png(run_figure(history, summary, title=what)),
        )
    ]
    delays = np.linspace(0.0, 2.0 * tau_c, 17)
    curve = max_error_curve(prepared, actuator, delays)
    fig = delay_sweep_figure({task.natural_frequency: curve}, title=f"{record}\n{structure}")
    ax = fig.axes[0]
    ax.axhline(target, color="0.4", ls="--", lw=0.8)
    ax.axvline(tau_c * _MS, color="0.4", ls=":", lw=0.8)
    figs.append(
        _Fig(
            "example_max_error_vs_delay",
            f"MAX error vs actuator delay for the example task (seed Fig. 6); dashed: the "
            f"{target:g} % target, dotted: the critical delay.",
            distributions.figure_png(fig),
        )
    )
    return figs, None


def _summary_figures(
    doc: FitsDocument,
    rows: pd.DataFrame,
    pooled: GroupEntry,
    target: float,
    delays_s: Sequence[float],
    study: str = "",
) -> list[_Fig]:
    """The failure-area figure of the pooled fit and the pdf comparisons."""
    figs: list[_Fig] = []
    d_area = _area_delay(float(pooled.mu), float(pooled.sigma), list(delays_s))
    fig = distributions.failure_area_figure(
        float(pooled.mu),
        float(pooled.sigma),
        d_area,
        target_pct=target,
        title=f"{study}: {labels.group_label(pooled.group)}" if study else "",
    )
    figs.append(
        _Fig(
            "failure_probability",
            f"Probability of exceeding the {target:g} % MAX-error target at an actuator delay "
            f"of {d_area * _MS:g} ms: the area of the fitted pdf left of the delay.",
            distributions.figure_png(fig),
        )
    )
    for col in _comparison_columns(doc, rows):
        curves, how = _comparison_curves(doc, rows, col)
        if len(curves) < 2:
            continue
        curves.sort(key=lambda c: stats.group_sort_key(col, c[0]))
        colors = distributions.group_colors([v for v, _, _ in curves], sort=False)
        name = labels.quantity_name(col)
        fig = distributions.pdf_comparison_figure(
            [(labels.value_label(col, v), m, s) for v, m, s in curves],
            colors=[colors[v] for v, _, _ in curves],
            title=f"{study}: fitted critical-delay laws by {name}"
            if study
            else f"fitted critical-delay laws by {name}",
        )
        figs.append(
            _Fig(
                f"pdf_by_{_slug(col)}",
                f"Fitted lognormal pdfs of the critical delay for each {name} "
                f"({'from the fits' if how == 'fits' else how}).",
                distributions.figure_png(fig),
            )
        )

    return figs


def _write(
    rep: Report,
    fmts: list[str],
    tables: list[Table],
    figs: list[_Fig],
    doc: FitsDocument,
    results_file: Path,
    rows: pd.DataFrame,
    excluded: dict[str, int],
    study: str = "",
) -> Report:
    """Write tables, figures and the documents of the requested formats."""
    out = rep.out_dir
    if "csv" in fmts or "latex" in fmts:
        (out / "tables").mkdir(exist_ok=True)
    for t in tables:
        if "csv" in fmts:
            p = out / "tables" / f"{t.name}.csv"
            _csv_frame(t).to_csv(p, index=False, float_format="%.17g")
            rep.files.append(p)
        if "latex" in fmts:
            p = out / "tables" / f"{t.name}.tex"
            p.write_text(t.to_latex(), encoding="utf-8")
            rep.files.append(p)
    header = _header(doc, rep.fits_source, results_file, rows, excluded)
    title = _report_title(study, doc)
    skipped = [f"{_runs_of(s['group'])} not fitted: {s['reason']}" for s in doc.skipped or []]
    all_notes = rep.notes + list(doc.notes or []) + skipped
    if "md" in fmts:
        (out / "figures").mkdir(exist_ok=True)
        for f in figs:
            p = out / "figures" / f"{f.name}.png"
            p.write_bytes(f.png)
            rep.files.append(p)
        p = out / "report.md"
        p.write_text(_markdown(title, header, tables, figs, all_notes), encoding="utf-8")
        rep.files.append(p)
    if "html" in fmts:
        p = out / "report.html"
        p.write_text(_html(title, header, tables, figs, all_notes), encoding="utf-8")
        rep.files.append(p)
    return rep


def _header(
    doc: FitsDocument,
    fits_source: str,
    results_file: Path,
    rows: pd.DataFrame,
    excluded: dict[str, int],
) -> list[tuple[str, str]]:
    ex = ", ".join(f"{k} {v}" for k, v in (doc.excluded or excluded).items() if v)
    return [
        ("results", str(results_file)),
        ("fits", fits_source),
        ("MAX-error target", f"{doc.target_pct:g} %"),
        ("runs used", f"{len(rows)}" + (f" (excluded: {ex})" if ex else "")),
        ("grouping", _grouping_text(doc) or "none (all runs pooled)"),
        ("estimator", str(doc.estimator or "")),
        ("rths", f"{__version__} (fits by {doc.rths_version or '?'})"),
    ]


_TITLE = "RTHS reliability report: critical delays"


def _runs_of(group: dict[str, Any]) -> str:
    """``"the runs with f = 1 Hz"`` (``"all runs"`` for the pooled group)."""
    return f"the runs with {labels.group_label(group)}" if group else "all runs"


def _grouping_text(doc: FitsDocument) -> str:
    """``"Bouc-Wen specimen (preset) and ductility demand D"``: the fits' grouping in words."""
    names = [labels.quantity_name(b) for b in doc.by or []]
    return " and ".join(names) if len(names) < 3 else ", ".join(names)


def _study_name(results_file: Path, raw: pd.DataFrame) -> str:
    """The study's name: its ``study`` column, else its study file's, else the directory's."""
    if "study" in raw.columns and raw["study"].notna().any():
        names = list(dict.fromkeys(raw["study"].dropna().astype(str)))
        if len(names) == 1:
            return names[0]
    study_file = results_file.parent / "study.toml"
    if study_file.is_file():
        try:
            name = tomllib.loads(study_file.read_text(encoding="utf-8")).get("name")
        except (tomllib.TOMLDecodeError, OSError, UnicodeDecodeError):
            name = None
        if isinstance(name, str) and name:
            return name
    return results_file.parent.resolve().name or str(results_file)


def _report_title(study: str, doc: FitsDocument) -> str:
    """``"Critical delays of paper-fig12-ductility by ductility demand D"``: one per report."""
    by = _grouping_text(doc)
    what = f"Critical delays of {study}" if study else "Critical delays"
    return f"{what} by {by}" if by else f"{what}, all runs pooled"


def _markdown(
    title: str,
    header: list[tuple[str, str]],
    tables: list[Table],
    figs: list[_Fig],
    notes: list[str],
) -> str:
    lines = [f"# {title}", "", f"*{_TITLE}*", ""]
    lines += [f"- **{k}**: {v}" for k, v in header]
    lines += ["", "## Tables", ""]
    for t in tables:
        lines += [f"### {t.title}", "", t.to_markdown(), ""]
        if t.note:
            lines += [f"*{t.note}*", ""]
    lines += ["## Figures", ""]
    for f in figs:
        lines += [f"![{f.caption}](figures/{f.name}.png)", "", f"*{f.caption}*", ""]
    if notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(lines)


_CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto;
       max-width: 1150px; padding: 0 1em; color: #222; line-height: 1.4; }
h1 { font-size: 1.6em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; }
dl.meta { display: grid; grid-template-columns: max-content 1fr; gap: .2em 1em; }
dl.meta dt { font-weight: 600; } dl.meta dd { margin: 0; }
table { border-collapse: collapse; margin: .3em 0 .3em; font-size: .92em; }
h3 { font-size: 1em; margin: 1.6em 0 .3em; }
th, td { padding: .25em .7em; border-bottom: 1px solid #ddd; }
thead th { border-bottom: 2px solid #555; }
tr.block td { border-top: 2px solid #999; }
td.r, th.r { text-align: right; font-variant-numeric: tabular-nums; }
td.l, th.l { text-align: left; }
p.note { font-size: .85em; color: #555; margin-top: 0; max-width: 60em; }
figure { margin: 1.5em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: .9em; color: #444; max-width: 60em; }
"""


def _html(
    title: str,
    header: list[tuple[str, str]],
    tables: list[Table],
    figs: list[_Fig],
    notes: list[str],
) -> str:
    e = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(title)} – RTHS report</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>{e(title)}</h1>",
        f'<p class="note">{e(_TITLE)}</p>',
        '<dl class="meta">',
        *[f"<dt>{e(k)}</dt><dd>{e(v)}</dd>" for k, v in header],
        "</dl>",
        "<h2>Tables</h2>",
    ]
    for t in tables:
        parts.append(t.to_html())
        if t.note:
            parts.append(f'<p class="note">{e(t.note)}</p>')
    parts.append("<h2>Figures</h2>")
    for f in figs:
        b64 = base64.b64encode(f.png).decode("ascii")
        parts.append(
            f'<figure id="{e(f.name)}"><img src="data:image/png;base64,{b64}" '
            f'alt="{e(f.caption)}"><figcaption>{e(f.caption)}</figcaption></figure>'
        )
    if notes:
        parts.append("<h2>Notes</h2><ul>" + "".join(f"<li>{e(n)}</li>" for n in notes) + "</ul>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
