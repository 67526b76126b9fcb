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
:func:`table4`, and for a study with servo-hydraulic rows
:func:`rths.report.servohydraulic.servo_hydraulic_table`) hold raw numbers in a DataFrame (the CSV) and a list of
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
from collections.abc import Sequence
from dataclasses import dataclass, field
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
from ..stats.fitsdocument import FitsDocument, GroupEntry
from .distributions import (
    distribution_figure,
    failure_area_figure,
    figure_png,
    group_colors,
    pdf_comparison_figure,
)
from .examples import _example_run_figures
from .labels import group_label, quantity_name, value_label
from .servohydraulic import servo_hydraulic_table
from .table4 import probe_columns, table4, table4_table
from .tables import (
    _MS,
    DEFAULT_DELAYS_S,
    Table,
    _csv_frame,
    _Fig,
    exceedance_table,
    fit_table,
    regression_table,
)

__all__ = ["FORMATS", "Report", "build_report"]

#: Output formats of :func:`build_report`.
FORMATS = ("md", "html", "latex", "csv")

_MAX_GROUP_FIGURES = 30  # beyond this a report becomes a picture book; say so instead


# --------------------------------------------------------------------------- #
# The report
# --------------------------------------------------------------------------- #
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
    # the pure-delay law at the plant's J1: only for studies with servo-hydraulic rows
    sh = servo_hydraulic_table(raw, target)
    if sh is not None:
        tables.append(sh)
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
        title = group_label(g.group)
        fig = distribution_figure(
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
                figure_png(fig),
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
    fig = failure_area_figure(
        float(pooled.mu),
        float(pooled.sigma),
        d_area,
        target_pct=target,
        title=f"{study}: {group_label(pooled.group)}" if study else "",
    )
    figs.append(
        _Fig(
            "failure_probability",
            f"Probability of exceeding the {target:g} % MAX-error target at an actuator delay "
            f"of {d_area * _MS:g} ms: the area of the fitted pdf left of the delay.",
            figure_png(fig),
        )
    )
    for col in _comparison_columns(doc, rows):
        curves, how = _comparison_curves(doc, rows, col)
        if len(curves) < 2:
            continue
        curves.sort(key=lambda c: stats.group_sort_key(col, c[0]))
        colors = group_colors([v for v, _, _ in curves], sort=False)
        name = quantity_name(col)
        fig = pdf_comparison_figure(
            [(value_label(col, v), m, s) for v, m, s in curves],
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
                figure_png(fig),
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
    return f"the runs with {group_label(group)}" if group else "all runs"


def _grouping_text(doc: FitsDocument) -> str:
    """``"Bouc-Wen specimen (preset) and ductility demand D"``: the fits' grouping in words."""
    names = [quantity_name(b) for b in doc.by or []]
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
