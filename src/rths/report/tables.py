"""The report's tables: :class:`Table` and :class:`Column`, fits, exceedance, regression.

A table (:func:`fit_table`, :func:`exceedance_table`, :func:`regression_table`,
:func:`rths.report.table4.table4_table`) holds raw numbers in a DataFrame (the
CSV) and a list of :class:`Column` formatters that render the same numbers for
people, as Markdown, HTML or LaTeX. Delays are in s in the fits and in ms in
every table (column names say so).
"""

from __future__ import annotations

import html
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ..errors import RthsInputError
from ..stats import reliability
from ..stats.fitsdocument import FitsDocument, GroupEntry
from ..stats.gof import GOF_LEVEL, poor_fit
from .labels import DASH, cell_text, column_label, format_probability, format_value, number_or_text

__all__ = [
    "DEFAULT_DELAYS_S",
    "Column",
    "Table",
    "exceedance_table",
    "fit_table",
    "regression_table",
    "tex_escape",
]

#: Delays of the probability-of-exceedance table, s.
DEFAULT_DELAYS_S = (0.001, 0.002, 0.004, 0.008)

_MS = 1e3
_DASH = DASH  # shown for a missing number; LaTeX gets "--"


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
        return format_value(x, sig=3)
    v = number_or_text(x)
    return v if isinstance(v, str) else format(v, spec)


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
        head = column_label(c)
        out.append(
            Column(
                head,
                tex_escape(head),
                lambda r, c=c: cell_text(c, r[c]) if bool(r[f"_has_{c}"]) else "all",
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


_POOR_FIT = "poor fit"


def _gof_text(r: pd.Series) -> str:
    """The GoF p-value, with "(poor fit)" below the test's level (:data:`GOF_LEVEL`)."""
    text = format_probability(r["gof_pvalue"])
    return f"{text} ({_POOR_FIT})" if poor_fit({"pvalue": r["gof_pvalue"]}) else text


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
        Column("GoF p-value", "GoF $p$-value", _gof_text),
    ]
    gof = next((g.gof["test"] for g in groups if g.gof), None)
    note = (
        "μ, σ: mean and standard deviation of ln(τc / 1 s), maximum likelihood "
        "(censored runs through the survival function); median = exp(μ). "
        + (f"CI: cluster bootstrap over records ({ctext}). " if ctext else "")
        + (
            f'GoF: {gof}; "{_POOR_FIT}": p-value below the test\'s level {GOF_LEVEL:g}.'
            if gof
            else ""
        )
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
    return format_probability(p)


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


# A figure of a report, the other thing a report holds besides its tables.
@dataclass
class _Fig:
    name: str
    caption: str
    png: bytes
