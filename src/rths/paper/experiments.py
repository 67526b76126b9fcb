"""The paper's studies (:data:`EXPERIMENTS`), their study files and quick variants.

Each :class:`PaperStudy` names a study file shipped as package data in
``rths/paper/studies/`` (the same files as ``orchestration/studies/paper-*.toml``)
and how the reproduction fits and reports it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import pandas as pd

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from ..batch.study import load_study, parse_study
from ..errors import RthsInputError
from ..stats.fitsdocument import FitsDocument, GroupEntry

__all__ = [
    "EXPERIMENTS",
    "QUICK_MOTIONS",
    "Experiment",
    "PaperStudy",
    "load_experiment_study",
    "studies_dir",
]


#: Quick variant: far-field records 1-4 (8 components) instead of all 22 (44 components).
QUICK_MOTIONS = "farfield/1,farfield/2,farfield/3,farfield/4"


@dataclass(frozen=True)
class PaperStudy:
    """One study of the reproduction.

    Attributes
    ----------
    key : str
        Key in ``reproduction.json`` (``figs3_4``, ``fig6``, ...).
    file : str
        Study file name in :func:`studies_dir`.
    figures : str
        The seed's figures or table it reproduces.
    by : tuple of str
        Grouping columns of its fits.
    ductility_bins : tuple of float, optional
        Ductility bin edges of its fits.
    quick : dict
        Study keys replaced in the quick variant.
    report : bool
        Write a ``rths report`` of it (Table 4 has its own table instead).
    """

    key: str
    file: str
    figures: str
    by: tuple[str, ...] = ()
    ductility_bins: tuple[float, ...] | None = None
    quick: dict[str, Any] = field(default_factory=dict)
    report: bool = True


#: The former name of :class:`PaperStudy` (confusable with :mod:`rths.stats.measured`,
#: the delay of a real experiment); kept as an alias for one release.
Experiment = PaperStudy

EXPERIMENTS: tuple[PaperStudy, ...] = (
    PaperStudy(
        "figs3_4",
        "paper-fig3-4-linear.toml",
        "Figs. 3-4",
        by=("natural_frequency",),
        quick={"motions": [QUICK_MOTIONS]},
    ),
    PaperStudy(
        "fig6",
        "paper-fig6-sweep.toml",
        "Fig. 6",
        by=("natural_frequency",),
        quick={"probe_delays": ["2ms", "4ms", "6ms", "8ms", "10ms"]},
    ),
    PaperStudy(
        "figs7_10",
        "paper-fig7-10-degradation.toml",
        "Figs. 7-10",
        by=("preset",),
        quick={"motions": [QUICK_MOTIONS]},
    ),
    PaperStudy(
        "fig11",
        "paper-fig11-frequency.toml",
        "Fig. 11",
        by=("natural_frequency",),
        quick={"motions": [QUICK_MOTIONS], "frequencies": [1.0, 3.0, 5.0]},
    ),
    PaperStudy(
        "fig12",
        "paper-fig12-ductility.toml",
        "Fig. 12",
        ductility_bins=(1.0, 2.0, 4.0, 8.0),
        quick={"motions": [QUICK_MOTIONS]},
    ),
    PaperStudy("table4", "paper-table4.toml", "Table 4", report=False),
)


def studies_dir() -> Path:
    """The directory of the paper's study files: ``rths/paper/studies`` (package data).

    The files ship inside the package (copies of the checkout's
    ``orchestration/studies/paper-*.toml``; a test keeps them identical), so
    ``rths reproduce`` finds them in any install, outside a checkout too.
    """
    root = resources.files(__package__) / "studies"
    if isinstance(root, Path) and any(root.glob("paper-*.toml")):
        return root
    raise RthsInputError(
        f"cannot find the paper's study files (paper-*.toml) in {root}, the rths "
        "package's studies: reinstall rths or pass --studies DIR"
    )


def _toml_value(v: Any) -> str:
    """A TOML literal of the study-file value types (no tomli-w dependency)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a valid TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML form for {v!r}")


def load_experiment_study(exp: PaperStudy, quick: bool, directory: Path | None = None):
    """The validated study of ``exp``, in its quick variant if asked.

    The quick variant is the study file with the keys of ``exp.quick``
    replaced and ``-quick`` appended to the name, re-validated by
    :func:`rths.batch.study.parse_study` (the study copy in the output directory is
    therefore the study that ran).
    """
    path = (directory or studies_dir()) / exp.file
    if not path.is_file():
        raise RthsInputError(
            f"study file not found: {path} (rths reproduce needs the paper's study "
            "files, shipped in rths/paper/studies; pass --studies DIR)"
        )
    if not quick:
        return load_study(path)
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    doc.update(exp.quick)
    doc["name"] = f"{doc.get('name', path.stem)}-quick"
    lines = [
        f"# quick variant of {exp.file} written by rths reproduce --quick",
        *(f"{k} = {_toml_value(v)}" for k, v in doc.items()),
    ]
    return parse_study("\n".join(lines) + "\n", path)


def _r(x: Any, nd: int = 4) -> float | None:
    """Round for the JSON document (None for missing/non-finite)."""
    if x is None:
        return None
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


def _groups(doc: FitsDocument | dict[str, Any], column: str | None = None) -> dict[Any, GroupEntry]:
    """Fitted groups of a fits document keyed by the value of ``column``, in reading order.

    With ``column=None`` the pooled group under key ``"all"``.
    """
    doc = FitsDocument.coerce(doc)
    if column is None:
        pooled = doc.pooled()
        return {} if pooled is None else {"all": pooled}
    return doc.groups_by(column)


def _fit_summary(g: GroupEntry) -> dict[str, Any]:
    """Key numbers of one fitted group (delays in ms).

    ``sd_ms`` is the standard deviation of the fitted lognormal itself,
    ``exp(mu + sigma**2 / 2) * sqrt(exp(sigma**2) - 1)``: the width of the
    pdf as the seed's figures draw it, over the delay in ms.
    """
    gof = g.gof or {}
    mu, sigma = float(g.mu), float(g.sigma)
    sd = math.exp(mu + 0.5 * sigma * sigma) * math.sqrt(math.expm1(sigma * sigma))
    return {
        "n": int(g.n),
        "n_censored": int(g.n_censored),
        "median_ms": _r(1e3 * float(g.median_s), 3),
        "sd_ms": _r(1e3 * sd, 3),
        "mu": _r(g.mu),
        "sigma": _r(g.sigma),
        "gof_pvalue": _r(gof.get("pvalue"), 3),
    }


def _study_numbers(exp: PaperStudy, rows: pd.DataFrame, doc: FitsDocument) -> dict[str, Any]:
    pooled = doc.pooled()
    out: dict[str, Any] = {"all": _fit_summary(pooled)} if pooled is not None else {}
    if "natural_frequency" in exp.by:
        out["by_frequency"] = {
            f"{k:g}": _fit_summary(g) for k, g in _groups(doc, "natural_frequency").items()
        }
    if "preset" in exp.by:
        out["by_preset"] = {k: _fit_summary(g) for k, g in _groups(doc, "preset").items()}
    if exp.ductility_bins:
        out["by_ductility_bin"] = {
            k: _fit_summary(g) for k, g in _groups(doc, "ductility_bin").items()
        }
        reg = doc.ductility_regression
        if reg is not None:
            out["regression"] = {
                "coefficients": {k: _r(v) for k, v in reg.coefficients.items()},
                "sigma": _r(reg.sigma),
                "n": reg.n,
                "n_censored": reg.n_censored,
                "ductility_range": [_r(x, 3) for x in reg.ductility_range],
            }
        d = pd.to_numeric(rows["ductility"], errors="coerce")
        out["ductility_by_scale"] = {
            f"{s:g}": _r(d[rows["scale"] == s].median(), 3) for s in sorted(rows["scale"].unique())
        }
    return out
