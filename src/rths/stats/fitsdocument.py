"""The fits document: lognormal fits of critical delays, as a typed object and a JSON file.

:func:`rths.stats.fit_results` returns a :class:`FitsDocument`; ``rths fit``
writes it to ``fits.json`` (:meth:`FitsDocument.write`) and ``rths assess``,
``rths report`` and ``rths reproduce`` read it back
(:meth:`FitsDocument.read`). The document holds

* one :class:`GroupEntry` per fitted group of runs (``groups``: the pooled
  group of all runs, ``group == {}``, then the groups of the ``by`` columns and
  ductility bins), with ``mu``, ``sigma`` of ``ln(tau_c / 1 s)``, their
  cluster-bootstrap intervals and the goodness of fit;
* the regression of ``ln tau_c`` on ``ln`` ductility demand
  (:class:`DuctilityRegression`, or None);
* what was fitted how (``estimator``, ``bootstrap``, ``by``,
  ``ductility_bins``, ``target_pct``, ``excluded``, ``skipped``, ``notes``).

Which group answers a question is decided here, once:
:meth:`FitsDocument.for_target` (the groups of a MAX-error target, in reading
order), :meth:`FitsDocument.group` (the group matching ``KEY=VALUE``
criteria typed on the command line), :meth:`FitsDocument.pooled` and
:meth:`FitsDocument.groups_by` (the groups of one column).

The JSON format (``"format": "rths-fits"``, ``"format_version": 1``) is
described in :func:`rths.stats.fit_results`; :meth:`FitsDocument.to_dict`
gives exactly its keys, in the order written, and a document read from a file
writes back byte for byte. :func:`jsonable` is the one cleaner of rths for
JSON output (NaN and infinities become ``null``, numpy scalars and arrays
become Python numbers and lists).

The objects are read-only; for one release they can also be read like the
dicts they replace (``doc["groups"][0]["mu"]``), but code should use the
attributes (``doc.groups[0].mu``).

This module needs only numpy, so the CLI can read fits files without
importing pandas or scipy.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from .. import __version__
from ..errors import RthsInputError

__all__ = [
    "FITS_FORMAT",
    "FITS_FORMAT_VERSION",
    "DuctilityRegression",
    "FitsDocument",
    "GroupEntry",
    "describe_group",
    "ductility_bin_range",
    "group_sort_key",
    "jsonable",
    "reading_order",
]

#: Name and version of the fits JSON format.
FITS_FORMAT = "rths-fits"
FITS_FORMAT_VERSION = 1


# --------------------------------------------------------------------------- #
# JSON
# --------------------------------------------------------------------------- #
def jsonable(o: Any) -> Any:
    """``o`` with only JSON types: NaN/inf -> None, numpy -> Python, tuples -> lists.

    Dict keys that are not strings become ``str(key)``; fits objects
    (:class:`FitsDocument`, :class:`GroupEntry`, :class:`DuctilityRegression`)
    become their :meth:`to_dict`. The result can be written with
    ``json.dumps(..., allow_nan=False)``.
    """
    if isinstance(o, _Entry):
        return jsonable(o.to_dict())
    if isinstance(o, float):  # also numpy.float64, a float subclass
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, np.generic):
        return jsonable(o.item())
    if isinstance(o, Mapping):
        return {k if isinstance(k, str) else str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    return o


_NUMBER_LIST = re.compile(
    r"\[\s*((?:-?[0-9][0-9.eE+-]*|null)(?:,\s*(?:-?[0-9][0-9.eE+-]*|null))*)\s*\]"
)


def _dumps(doc: Any) -> str:
    """The fits JSON text: indent 1, lists of numbers on one line, NaN as null."""
    text = json.dumps(jsonable(doc), indent=1, allow_nan=False)
    # the bootstrap replicates would otherwise take one line per number
    return _NUMBER_LIST.sub(
        lambda m: "[" + re.sub(r"\s+", "", m.group(1)).replace(",", ", ") + "]", text
    )


# --------------------------------------------------------------------------- #
# Group keys
# --------------------------------------------------------------------------- #
def _g(x: float) -> str:
    return f"{x:g}"


def ductility_bin_range(label: str) -> list[float | None]:
    """``[lo, hi]`` of a :func:`rths.stats.ductility_bin_labels` label (None for an open end)."""
    if label.startswith("<"):
        return [None, float(label[1:])]
    if label.startswith(">="):
        return [float(label[2:]), None]
    lo, hi = label.strip("[)").split(",")
    return [float(lo), float(hi)]


def group_sort_key(column: str, value: Any) -> tuple:
    """Sort key of a group value in reading order, the same everywhere groups are listed.

    Ductility bins (:func:`rths.stats.ductility_bin_labels`) by their lower
    edge, so ``"<1", "[1, 2)", ..., ">=8"``; Bouc-Wen presets as
    :data:`rths.physics.boucwen.PRESETS` lists them (none, then slight, moderate,
    significant); numbers by value; text alphabetically; missing values last.
    """
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return (3, 0.0, "")
    if column == "preset" and isinstance(value, str):
        # here, not at the top: boucwen loads the numba kernels, which reading
        # a fits file (rths assess) does not need
        from ..physics.boucwen import PRESETS

        known = list(PRESETS)
        if value in known:
            return (1, float(known.index(value)), "")
        return (1, math.inf, value)
    if column == "ductility_bin" and isinstance(value, str):
        try:
            lo, _ = ductility_bin_range(value)
        except ValueError:
            return (2, 0.0, value)
        return (0, -math.inf if lo is None else lo, value)
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return (0, float(value), "")
    return (1, 0.0, str(value))


def reading_order(groups: Sequence[Any]) -> list[Any]:
    """Fit groups (entries with a ``group`` mapping) in reading order.

    The pooled group first, then per grouping level (the same columns) in the
    order the groups have them, each level sorted by :func:`group_sort_key`
    of its values (bins by their lower edge). Accepts :class:`GroupEntry`
    objects and plain dicts alike.
    """
    levels: list[tuple[str, ...]] = []
    for g in groups:
        cols = tuple(g["group"])
        if cols not in levels:
            levels.append(cols)

    def key(g: Any) -> tuple:
        cols = tuple(g["group"])
        return (
            len(cols) > 0,
            levels.index(cols),
            tuple(group_sort_key(c, g["group"][c]) for c in cols),
        )

    return sorted(groups, key=key)


def check_target(
    targets: Sequence[float], target_pct: float | None, holder: str, missing: str, listed: str
) -> None:
    """Raise unless ``target_pct`` picks one of ``targets`` (MAX-error targets, %).

    ``None`` picks the only target; with several, the user must choose. The
    message names what holds them: ``holder`` ("the fits file holds"),
    ``missing`` ("no fit for target") and ``listed`` ("targets").
    """
    known = ", ".join(f"{t:g}" for t in targets)
    if target_pct is None:
        if len(targets) > 1:
            raise RthsInputError(f"{holder} several targets ({known} %); choose one with --target")
        return
    target = float(target_pct)
    if not any(math.isclose(target, t) for t in targets):
        raise RthsInputError(f"{missing} {target:g} % ({listed}: {known})")


def describe_group(group: Mapping[str, Any]) -> str:
    """``"preset=moderate natural_frequency=1"``, or ``"(all)"`` for the pooled group."""
    if not group:
        return "(all)"
    return " ".join(f"{k}={_fmt_value(v)}" for k, v in group.items())


def _fmt_value(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v).replace(" ", "")


def _matches(stored: Any, text: str, bin_range: Sequence[Any] | None = None) -> bool:
    """Does a group's stored value match a KEY=VALUE text from the command line?"""
    t = text.strip()
    if stored is None:
        return t.lower() in ("null", "none", "nan", "")
    if isinstance(stored, bool):
        return t.lower() in (("true", "1", "yes") if stored else ("false", "0", "no"))
    if isinstance(stored, (int, float)):
        try:
            return math.isclose(float(stored), float(t), rel_tol=1e-9, abs_tol=1e-12)
        except ValueError:
            return False
    if str(stored).replace(" ", "") == t.replace(" ", ""):
        return True
    if bin_range is not None:
        # A ductility bin also matches a ductility value inside it.
        try:
            x = float(t)
        except ValueError:
            return False
        lo, hi = bin_range
        return (lo is None or x >= lo) and (hi is None or x < hi)
    return False


# --------------------------------------------------------------------------- #
# Typed entries
# --------------------------------------------------------------------------- #
def _plain(v: Any) -> Any:
    """A deep copy of ``v`` with fits objects turned into dicts (no JSON cleaning)."""
    if isinstance(v, _Entry):
        return v.to_dict()
    if isinstance(v, Mapping):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


class _Entry(Mapping):
    """Base of the fits objects: JSON keys in written order, and read-only dict access.

    ``_KEYS`` lists ``(key, always)``: the JSON keys in the order the writer
    puts them, ``always`` False for keys written only when not None. Keys of a
    read dict that the class does not know are kept in ``extra`` and written
    after the known ones, so nothing read is lost.
    """

    _KEYS: ClassVar[tuple[tuple[str, bool], ...]] = ()
    _REQUIRED: ClassVar[tuple[str, ...]] = ()
    _NAME: ClassVar[str] = ""

    extra: dict[str, Any]

    def _view(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, always in self._KEYS:
            v = getattr(self, key)
            if always or v is not None:
                out[key] = v
        out.update(self.extra)
        return out

    def to_dict(self) -> dict[str, Any]:
        """The JSON object (plain dicts and lists, keys in the written order)."""
        return _plain(self._view())

    # read-only Mapping access, for code written against the dict (one release)
    def __getitem__(self, key: str) -> Any:
        return self._view()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._view())

    def __len__(self) -> int:
        return len(self._view())

    @classmethod
    def _fields_from(cls, d: Mapping[str, Any], where: str) -> dict[str, Any]:
        if not isinstance(d, Mapping):
            raise RthsInputError(f"{where} must be a JSON object, got {type(d).__name__}")
        missing = [k for k in cls._REQUIRED if k not in d]
        if missing:
            raise RthsInputError(f"{where} lacks {'/'.join(missing)}")
        known = {k for k, _ in cls._KEYS}
        kw = {k: d[k] for k in known if k in d}
        kw["extra"] = {k: v for k, v in d.items() if k not in known}
        return kw


def _check_number(where: str, key: str, v: Any, *, none_ok: bool = True) -> None:
    if v is None and none_ok:
        return
    if not _is_number(v):
        raise RthsInputError(f"{where}: {key} must be a number, got {v!r}")


@dataclass(frozen=True, eq=False)
class GroupEntry(_Entry):
    """The fit of one group of runs, as the fits document stores it.

    Attributes
    ----------
    group : dict
        Column -> value defining the group (``{}``: all runs pooled).
    mu, sigma : float or None
        Mean and standard deviation of ``ln(tau_c / 1 s)`` (None: not fitted).
    target_pct : float
        MAX-error target the critical delays refer to, %.
    n, n_censored, n_clusters : int
        Runs, right-censored runs, ground-motion records.
    median_s : float
        ``exp(mu)``, s.
    ductility_bin_range : list or None
        ``[lo, hi]`` of a ``ductility_bin`` group (None for an open end).
    ci : dict or None
        Bootstrap intervals: ``mu``, ``sigma``, ``median_s`` -> ``[lo, hi]``,
        ``confidence_level``, ``method``, ``n_resamples``, ``n_degenerate``.
    se : dict or None
        Bootstrap standard errors ``mu``, ``sigma``.
    replicates : dict or None
        Bootstrap replicates ``mu``, ``sigma`` (lists).
    gof : dict or None
        Goodness of fit ``statistic``, ``pvalue``, ``test`` (None if censored).
    note : str or None
        Why ``ci`` or ``gof`` are missing.
    extra : dict
        Keys this version does not know (kept, written back).
    """

    group: dict[str, Any]
    mu: float | None
    sigma: float | None
    target_pct: float
    n: int | None = None
    n_censored: int | None = None
    n_clusters: int | None = None
    median_s: float | None = None
    ductility_bin_range: list[float | None] | None = None
    ci: dict[str, Any] | None = None
    se: dict[str, Any] | None = None
    replicates: dict[str, Any] | None = None
    gof: dict[str, Any] | None = None
    note: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    _KEYS: ClassVar = (
        ("group", True),
        ("n", True),
        ("n_censored", True),
        ("n_clusters", True),
        ("mu", True),
        ("sigma", True),
        ("median_s", True),
        ("target_pct", True),
        ("ductility_bin_range", False),
        ("ci", True),
        ("se", False),
        ("replicates", False),
        ("gof", True),
        ("note", False),
    )
    _REQUIRED: ClassVar = ("group", "mu", "sigma", "target_pct")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "group entry") -> GroupEntry:
        """A group entry from its JSON object; ``where`` names it in errors."""
        if isinstance(d, GroupEntry):
            return d
        kw = cls._fields_from(d, where)
        if not isinstance(kw["group"], Mapping):
            raise RthsInputError(f"{where}: group must be an object, got {kw['group']!r}")
        for key in ("mu", "sigma"):
            _check_number(where, key, kw[key])
        _check_number(where, "target_pct", kw["target_pct"], none_ok=False)
        kw["group"] = dict(kw["group"])
        return cls(**kw)

    @property
    def label(self) -> str:
        """:func:`describe_group` of the group (``"(all)"`` for the pooled one)."""
        return describe_group(self.group)

    @property
    def is_pooled(self) -> bool:
        """True for the group of all runs (``group == {}``)."""
        return not self.group

    def replicate_arrays(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Bootstrap replicates ``(mu, sigma)`` as arrays, None if not stored."""
        reps = self.replicates or {}
        mu_r = np.asarray(reps.get("mu") or [], float)
        sg_r = np.asarray(reps.get("sigma") or [], float)
        if mu_r.size > 0 and mu_r.size == sg_r.size:
            return mu_r, sg_r
        return None


@dataclass(frozen=True, eq=False)
class DuctilityRegression(_Entry):
    """The regression ``ln tau_c = b0 + b1 ln D [+ b2 ln f] + sigma eps`` of a fits document.

    Attributes
    ----------
    coefficients : dict
        ``intercept``, ``ln_ductility`` [, ``ln_natural_frequency``] (``ln`` of s).
    sigma : float
        Residual sigma (MLE).
    target_pct : float
        MAX-error target, %.
    model : str
        The formula in words.
    covariates : list of str
        ``["ln_ductility"]`` or ``["ln_ductility", "ln_natural_frequency"]``.
    sigma_model : str
        ``"constant"`` or ``"abs-residual"``.
    sigma_coefficients : dict or None
        ``intercept``, ``ln_ductility`` of ``sigma(D)`` (abs-residual model).
    n, n_censored, n_clusters : int
        Runs, censored runs, ground-motion records used.
    ductility_range, natural_frequency_range : list or None
        Fitted ranges of D (-) and f (Hz).
    sigma_formula : str or None
        How ``sigma_coefficients`` are applied.
    ci : dict or None
        Bootstrap intervals (``coefficients`` -> [lo, hi], ``sigma``, ...).
    replicates : dict or None
        Bootstrap replicates of ``coefficients``, ``sigma``
        [, ``sigma_coefficients``].
    extra : dict
        Keys this version does not know (kept, written back).

    See :func:`rths.stats.fit_ductility_regression`.
    """

    coefficients: dict[str, float]
    sigma: float
    target_pct: float
    model: str | None = None
    covariates: list[str] = field(default_factory=lambda: ["ln_ductility"])
    sigma_model: str = "constant"
    sigma_coefficients: dict[str, float] | None = None
    n: int | None = None
    n_censored: int | None = None
    n_clusters: int | None = None
    ductility_range: list[float] | None = None
    natural_frequency_range: list[float] | None = None
    sigma_formula: str | None = None
    ci: dict[str, Any] | None = None
    replicates: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    _KEYS: ClassVar = (
        ("model", True),
        ("covariates", True),
        ("coefficients", True),
        ("sigma", True),
        ("sigma_model", True),
        ("sigma_coefficients", True),
        ("n", True),
        ("n_censored", True),
        ("n_clusters", True),
        ("target_pct", True),
        ("ductility_range", True),
        ("natural_frequency_range", False),
        ("sigma_formula", False),
        ("ci", True),
        ("replicates", False),
    )
    _REQUIRED: ClassVar = ("coefficients", "sigma", "target_pct")

    @classmethod
    def from_dict(
        cls, d: Mapping[str, Any], where: str = "ductility_regression"
    ) -> DuctilityRegression:
        """The regression from its JSON object; ``where`` names it in errors."""
        if isinstance(d, DuctilityRegression):
            return d
        kw = cls._fields_from(d, where)
        coef = kw["coefficients"]
        if not isinstance(coef, Mapping) or not all(_is_number(v) for v in coef.values()):
            raise RthsInputError(f"{where}: coefficients must map names to numbers, got {coef!r}")
        _check_number(where, "sigma", kw["sigma"], none_ok=False)
        _check_number(where, "target_pct", kw["target_pct"], none_ok=False)
        kw["coefficients"] = dict(coef)
        if kw.get("covariates") is None:
            kw.pop("covariates", None)
        return cls(**kw)

    @property
    def uses_frequency(self) -> bool:
        """True if ``ln(natural_frequency)`` is a covariate (then ``mu`` needs f)."""
        return "ln_natural_frequency" in (self.covariates or [])


#: Document keys in the order written, and their defaults when a dict lacks them.
_DOC_DEFAULTS: dict[str, Any] = {
    "format": FITS_FORMAT,
    "format_version": FITS_FORMAT_VERSION,
    "estimator": None,
    "rths_version": None,
    "source": None,
    "created_utc": None,
    "target_pct": None,
    "by": [],
    "ductility_bins": None,
    "bootstrap": None,
    "excluded": {},
    "groups": (),
    "skipped": [],
    "ductility_regression": None,
    "notes": [],
}


@dataclass(frozen=True, eq=False)
class FitsDocument(_Entry):
    """The fits document: every group's lognormal fit and the ductility regression.

    Attributes (the JSON keys, see :func:`rths.stats.fit_results`)
    -------------------------------------------------------------
    groups : tuple of GroupEntry
        Fitted groups, pooled group first.
    ductility_regression : DuctilityRegression or None
    target_pct : float or None
        MAX-error target of the fits, %.
    by : list of str
        Grouping columns (``ductility_bin`` last, with ``ductility_bins``).
    ductility_bins : list of float or None
        Ductility bin edges.
    skipped : list of dict
        Groups that could not be fitted: ``group``, ``n``, ``n_censored``, ``reason``.
    notes : list of str
        E.g. why the regression is missing.
    excluded : dict
        Rows left out, by reason (``status_not_ok``, ``no_critical_delay``,
        ``other_target``).
    bootstrap : dict or None
        ``confidence_level``, ``method``, ``n_resamples``, ``seed``, ``cluster``.
    estimator, rths_version, source, created_utc : str or None
        How, by which rths, from what and when the fits were made.
    format, format_version
        ``"rths-fits"``, 1.
    extra : dict
        Keys this version does not know (kept, written back).
    """

    groups: tuple[GroupEntry, ...] = ()
    ductility_regression: DuctilityRegression | None = None
    target_pct: float | None = None
    by: list[str] = field(default_factory=list)
    ductility_bins: list[float] | None = None
    skipped: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    excluded: dict[str, int] = field(default_factory=dict)
    bootstrap: dict[str, Any] | None = None
    estimator: str | None = None
    rths_version: str | None = None
    source: str | None = None
    created_utc: str | None = None
    format: str = FITS_FORMAT
    format_version: int = FITS_FORMAT_VERSION
    extra: dict[str, Any] = field(default_factory=dict)

    _KEYS: ClassVar = tuple((k, True) for k in _DOC_DEFAULTS)

    def _view(self) -> dict[str, Any]:
        out = super()._view()
        out["groups"] = list(self.groups)  # a list, as in the dict it replaces
        return out

    # ---- JSON I/O
    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "the fits document") -> FitsDocument:
        """Check and type a fits document given as a dict (e.g. ``json.load``'s).

        Keys missing from ``d`` take their defaults, so a partial document
        (say, only ``groups``) is accepted; ``where`` (a file name) starts
        every error message.

        Raises
        ------
        RthsInputError
            If ``d`` is not a fits document: another ``format``, an unknown
            ``format_version``, no ``groups`` list, a group without
            ``group``/``mu``/``sigma``/``target_pct``, or a malformed
            ``ductility_regression``.
        """
        if isinstance(d, FitsDocument):
            return d
        if not isinstance(d, Mapping) or not isinstance(d.get("groups"), (list, tuple)):
            raise RthsInputError(f"{where} is not an rths fits file (no 'groups' list)")
        fmt = d.get("format", FITS_FORMAT)
        if fmt != FITS_FORMAT:
            raise RthsInputError(
                f"{where} is not an rths fits file (format {fmt!r}, expected {FITS_FORMAT!r})"
            )
        version = d.get("format_version", FITS_FORMAT_VERSION)
        if version != FITS_FORMAT_VERSION:
            raise RthsInputError(
                f"{where}: format_version {version!r} of the fits file is not supported; "
                f"rths {__version__} reads version {FITS_FORMAT_VERSION} (refit with rths fit)"
            )
        kw = cls._fields_from(d, where)
        groups = []
        for k, g in enumerate(d["groups"]):
            if not isinstance(g, Mapping) or not all(key in g for key in GroupEntry._REQUIRED):
                raise RthsInputError(f"{where}: group {k} lacks group/mu/sigma/target_pct")
            groups.append(GroupEntry.from_dict(g, f"{where}: group {k}"))
        kw["groups"] = tuple(groups)
        reg = d.get("ductility_regression")
        kw["ductility_regression"] = (
            DuctilityRegression.from_dict(reg, f"{where}: ductility_regression") if reg else None
        )
        if kw.get("target_pct") is not None:
            _check_number(where, "target_pct", kw["target_pct"])
        for key in ("by", "skipped", "notes", "excluded"):
            if kw.get(key) is None:
                kw[key] = _plain(_DOC_DEFAULTS[key])
        return cls(**kw)

    @classmethod
    def coerce(cls, doc: FitsDocument | Mapping[str, Any]) -> FitsDocument:
        """``doc`` itself if a :class:`FitsDocument`, else :meth:`from_dict` of it."""
        return doc if isinstance(doc, FitsDocument) else cls.from_dict(doc)

    @classmethod
    def read(cls, path: str | Path) -> FitsDocument:
        """Read and check a fits JSON file.

        Raises
        ------
        RthsInputError
            If the file is missing, not JSON (the message gives line and
            column), or not a fits document of this format version (the
            message names the file).
        """
        p = Path(path)
        if not p.is_file():
            raise RthsInputError(f"fits file not found: {p}")
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise RthsInputError(f"cannot read {p} as JSON: {exc}") from None
        return cls.from_dict(d, str(p))

    def dumps(self) -> str:
        """The JSON text :meth:`write` writes (without the final newline)."""
        return _dumps(self.to_dict())

    def write(self, path: str | Path) -> Path:
        """Write the document as JSON (NaN becomes null); returns the path.

        Lists of numbers are written on one line (the bootstrap replicates
        would otherwise take one line per number).
        """
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(self.dumps() + "\n", encoding="utf-8")
        return p

    def replace(self, **changes: Any) -> FitsDocument:
        """A copy with some attributes changed (the document itself is read-only)."""
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        kw.update(changes)
        return FitsDocument(**kw)

    # ---- selection
    def _own_groups(self) -> list[GroupEntry]:
        """The groups of the document's own target (all if it has none), in reading order."""
        tgt = self.target_pct
        own = [g for g in self.groups if tgt is None or math.isclose(g.target_pct, tgt)]
        return reading_order(own)

    def targets(self) -> list[float]:
        """The MAX-error targets of the groups, %, ascending."""
        return sorted({float(g.target_pct) for g in self.groups})

    def for_target(self, target_pct: float | None = None) -> list[GroupEntry]:
        """The groups fitted for a MAX-error target, in reading order.

        Parameters
        ----------
        target_pct : float, optional
            The target, %; needed only if the groups hold several.

        Raises
        ------
        RthsInputError
            No groups, several targets and none chosen, or none for ``target_pct``.
        """
        if not self.groups:
            raise RthsInputError("the fits file has no groups")
        check_target(
            self.targets(), target_pct, "the fits file holds", "no fit for target", "targets"
        )
        if target_pct is None:
            return reading_order(list(self.groups))
        return reading_order(
            [g for g in self.groups if math.isclose(g.target_pct, float(target_pct))]
        )

    def group(
        self, criteria: Mapping[str, str] | None = None, *, target_pct: float | None = None
    ) -> GroupEntry:
        """The group whose ``group`` keys are exactly ``criteria``'s and match their values.

        Without criteria the pooled group (``group == {}``). Values are
        compared as numbers where the stored value is numeric; a
        ``ductility_bin`` group also matches a ductility value inside the bin.

        Parameters
        ----------
        criteria : mapping of str to str, optional
            ``{column: value}`` as typed on the command line (``--group``).
        target_pct : float, optional
            The MAX-error target, % (needed only if the document holds several).

        Raises
        ------
        RthsInputError
            If no group, or more than one, matches (the message lists the groups).
        """
        groups = self.for_target(target_pct)
        crit = dict(criteria or {})
        found = [
            g
            for g in groups
            if set(g.group) == set(crit)
            and all(
                _matches(g.group[k], v, g.ductility_bin_range if k == "ductility_bin" else None)
                for k, v in crit.items()
            )
        ]
        if len(found) == 1:
            return found[0]
        avail = "; ".join(g.label for g in groups)
        want = describe_group(crit) if crit else "(all)"
        skipped = [describe_group(s["group"]) for s in self.skipped or []]
        extra = f" (not fitted: {'; '.join(skipped)})" if skipped else ""
        if not found:
            raise RthsInputError(f"no fit group {want}; groups: {avail}{extra}")
        raise RthsInputError(f"group {want} is ambiguous; groups: {avail}")

    def pooled(self) -> GroupEntry | None:
        """The pooled group (all runs, ``group == {}``) of the document's target, or None."""
        return next((g for g in self._own_groups() if g.is_pooled), None)

    def groups_by(self, column: str) -> dict[Any, GroupEntry]:
        """The groups of ``column`` alone (``group == {column: value}``), by value, in reading order."""
        return {g.group[column]: g for g in self._own_groups() if set(g.group) == {column}}

    def regression_for(self, target_pct: float | None = None) -> DuctilityRegression | None:
        """The ductility regression if it is for ``target_pct`` (default the document's), else None."""
        reg = self.ductility_regression
        tgt = self.target_pct if target_pct is None else target_pct
        if reg is None or (tgt is not None and not math.isclose(reg.target_pct, float(tgt))):
            return None
        return reg
