"""Reading a study's results table: usable rows, clusters, ductility bins.

:func:`load_results` reads ``results.parquet`` (or CSV) and keeps the rows a
fit can use (:func:`select_usable_rows`); :func:`cluster_keys` names each
row's ground-motion record (the bootstrap's cluster) and
:func:`ductility_bin_labels` bins the ductility demand.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import RthsInputError

__all__ = [
    "REQUIRED_COLUMNS",
    "cluster_keys",
    "ductility_bin_labels",
    "load_results",
    "select_usable_rows",
]

#: Columns of results.parquet that fitting needs (besides ``record``/``record_id``).
REQUIRED_COLUMNS = ("critical_delay_s", "censored", "target_pct")


def cluster_keys(df: pd.DataFrame) -> pd.Series:
    """Cluster (ground-motion record) key of each row of a results table.

    The components of one record are correlated, so a bootstrap resamples
    records, not rows. A row's key is:

    * ``"rsn:<n>"`` when the table has an ``rsn`` column and the row's RSN
      (PEER record sequence number) is not null. The RSN names the record
      whatever it was loaded from, so the two components of a record read
      from two files (``RSN953_NORTHR_MUL009.AT2`` and ``..._MUL279.AT2``)
      are one cluster, as are a built-in record and the same record from a
      file. The two components of a built-in record share their RSN, so for
      them this gives the clusters of the record number.
    * otherwise the record number (column ``record``), prefixed with the
      first part of ``record_id`` (the record set, ``"farfield/2/a"`` ->
      ``"farfield/2"``) when that column is present, so that record 2 of two
      different sets are different clusters; the component is never part of
      the key. For motion files without an RSN, ``record`` is the file's
      position, so every such file is its own cluster.
    * without a ``record`` column, ``record_id`` without its last part.

    Parameters
    ----------
    df : DataFrame
        Results rows (:func:`load_results`).

    Returns
    -------
    Series of str
        One key per row, aligned with ``df``.

    Raises
    ------
    RthsInputError
        Neither a ``record`` nor a ``record_id`` column.
    """
    if "record" in df.columns:
        rec = df["record"].astype(str)
        if "record_id" in df.columns:
            prefix = df["record_id"].astype(str).str.split("/", n=1).str[0]
            keys = prefix + "/" + rec
        else:
            keys = rec
    elif "record_id" in df.columns:
        # Without a record number, drop the trailing component from record_id.
        keys = df["record_id"].astype(str).str.rsplit("/", n=1).str[0]
    else:
        raise RthsInputError("results have neither a 'record' nor a 'record_id' column")
    if "rsn" in df.columns:
        # A column with nulls reads back from parquet as float (960.0): print
        # the integer. The "rsn:" prefix keeps these keys apart from the
        # fallback ones ("farfield/2", or bare record numbers).
        rsn = pd.to_numeric(df["rsn"], errors="coerce")
        known = rsn.notna()
        if known.any():
            keys = keys.copy()
            keys[known] = "rsn:" + rsn[known].astype("int64").astype(str)
    return keys


def load_results(path: str | Path) -> tuple[pd.DataFrame, dict[str, int]]:
    """Read a study's ``results.parquet`` and keep the rows usable for fits.

    Parameters
    ----------
    path : str or Path
        The parquet file, or the study directory that contains
        ``results.parquet``.

    Returns
    -------
    rows : DataFrame
        Rows with ``status == "ok"`` and a finite critical delay > 0 s.
    excluded : dict
        ``{"status_not_ok": n, "no_critical_delay": m}``: rows left out.

    Raises
    ------
    RthsInputError
        Missing file, unreadable file, missing columns, or no usable row.
    """
    p = Path(path)
    if p.is_dir():
        p = p / "results.parquet"
    if not p.is_file():
        raise RthsInputError(f"results file not found: {p}")
    try:
        df = pd.read_parquet(p)
    except Exception as exc:  # pyarrow raises several unrelated types
        raise RthsInputError(f"cannot read {p} as parquet: {exc}") from None
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise RthsInputError(
            f"{p}: missing column(s) {', '.join(missing)} (a results table with critical "
            f"delays is needed; columns present: {', '.join(map(str, df.columns))})"
        )
    rows, excluded = select_usable_rows(df)
    if rows.empty:
        raise RthsInputError(
            f"{p}: no usable critical delays ({len(df)} rows; excluded: "
            + ", ".join(f"{k}={v}" for k, v in excluded.items())
            + ")"
        )
    cluster_keys(rows)  # fail early without record columns
    return rows, excluded


def select_usable_rows(df: pd.DataFrame) -> tuple[pd.DataFrame, dict[str, int]]:
    """Rows with status "ok" and a finite critical delay > 0 s, plus exclusion counts."""
    if "status" in df.columns:
        ok = df["status"].astype(str).eq("ok").to_numpy()
    else:
        ok = np.ones(len(df), dtype=bool)
    tau = pd.to_numeric(df["critical_delay_s"], errors="coerce").to_numpy(dtype=float)
    good = np.isfinite(tau) & (tau > 0)
    excluded = {
        "status_not_ok": int((~ok).sum()),
        "no_critical_delay": int((ok & ~good).sum()),
    }
    rows = df.loc[ok & good].copy()
    rows["critical_delay_s"] = tau[ok & good]
    rows["censored"] = rows["censored"].fillna(False).astype(bool)
    return rows, excluded


def ductility_bin_labels(ductility: Any, edges: Sequence[float]) -> pd.Series:
    """Label each ductility demand with its bin.

    Edges ``e0 < e1 < ... < ek`` make bins ``"<e0"``, ``"[e0, e1)"``, ...,
    ``">=ek"`` (the open-ended ones only appear if populated); a missing or
    non-positive ductility gets no label (NaN).

    Parameters
    ----------
    ductility : array_like
        Ductility demands (peak displacement / yield displacement, -).
    edges : sequence of float
        Increasing bin edges (-).
    """
    e = np.asarray(list(edges), dtype=float)
    if e.size == 0 or not np.all(np.isfinite(e)) or np.any(np.diff(e) <= 0) or e[0] <= 0:
        raise RthsInputError(f"ductility bins must be increasing and > 0, got {list(edges)}")
    d = pd.to_numeric(pd.Series(ductility), errors="coerce").to_numpy(dtype=float)
    labels = [f"<{_g(e[0])}"]
    labels += [f"[{_g(lo)}, {_g(hi)})" for lo, hi in zip(e[:-1], e[1:], strict=True)]
    labels.append(f">={_g(e[-1])}")
    k = np.searchsorted(e, d, side="right")
    out = np.array(labels, dtype=object)[np.clip(k, 0, len(labels) - 1)]
    out[~(np.isfinite(d) & (d > 0))] = None
    index = ductility.index if isinstance(ductility, pd.Series) else None
    return pd.Series(out, index=index, dtype=object)


def _g(x: float) -> str:
    return f"{x:g}"
