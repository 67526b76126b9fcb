"""Table 4 of the paper: ductility demand, probability of exceedance and MAX error by scale.

:func:`table4` computes it from a study's rows and fits, :func:`table4_table`
renders it as a :class:`rths.report.tables.Table`; :func:`probe_columns` finds
the MAX-error probe columns (``max_error_pct_at_<d>ms``) of a results table.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from ..batch.study import probe_ductility_column
from ..errors import RthsInputError
from ..stats import reliability
from ..stats.fitsdocument import FitsDocument
from .tables import _MS, Column, Table, _num, _p_text

__all__ = ["probe_columns", "table4", "table4_table"]

_PROBE = re.compile(r"^max_error_pct_at_([0-9]+(?:p[0-9]+)?)ms$")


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
        dcol = None if col is None else probe_ductility_column(d)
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
