"""Reproduce the seed paper end to end: every study, fit, report and key number.

:func:`reproduce` runs the ``orchestration/studies/paper-*.toml`` studies
through :func:`rths.orchestration.run_study` (so a re-run resumes), fits them
(:func:`rths.stats.fit_results`), writes each study's report
(:func:`rths.report.build_report`) and adds what is not a study:

* Fig. 1: one exact-vs-delayed linear run (2 Hz, 2 ms), with a ranking of the
  44 far-field components, unscaled and FEMA-normalised, by closeness to the
  seed's 45.5 mm / 54.1 %;
* Fig. 2: hysteresis loops of the Bouc-Wen specimen (no degradation,
  stiffness and strength degradation, pinching) under the Fig. 6 record;
* Fig. 6: the MAX-error-vs-delay curves drawn from the probe columns;
* Table 4: :func:`rths.report.table4` of the Gazli study with the ductility
  regression of the Fig. 12 study;
* a convention sweep of Table 4 (energy normalisation, damping, actuator
  model, zero padding, post-yield stiffness, degradation rate), each with
  its own u_y solved for the seed's ductility 1.111 at scale 1;
* a structure scan of Table 4 (4 rad/s, 1-4 Hz, 10 and 20 % damping) beside
  the closed-form stability limit of the delay
  (:func:`rths.criticaldelay.stability_limit_delay`).

Output directory::

    DIR/<study>/              one study directory each (results, fits.json, report/)
    DIR/fig1/                 fig1.json and the run figures
    DIR/fig2/                 fig2.json and fig2_hysteresis.png
    DIR/fig6.png              MAX error vs delay, 1-5 Hz
    DIR/table4.csv, .md       the seed's Table 4, ours
    DIR/conventions.csv, .md  the convention sweep of Table 4
    DIR/table4_structure.csv, .md  Table 4 at 4 rad/s, 1-4 Hz and 10/20 %
                              damping, with the linear stability limit
    DIR/reproduction.json     the key numbers per figure/table, checks, timings

The quick variant (``quick=True``) uses 8 far-field components (records 1-4)
instead of 44, three frequencies in Fig. 11, five probe delays in Fig. 6 and
fewer bootstrap resamples; the study names get a ``-quick`` suffix.
"""

from __future__ import annotations

import json
import math
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from .. import __version__
from ..errors import RthsInputError
from ..simulation.engines import check_engine

__all__ = [
    "EXPERIMENTS",
    "PAPER",
    "Experiment",
    "quick_numbers",
    "reproduce",
    "solve_yield_displacement",
    "studies_dir",
]

#: The seed's numbers (Fig. 1 from its text, Table 4 in full: ductility demand,
#: probability of exceedance [%] and MAX error [%] per delay [ms], at scales 1-4).
PAPER: dict[str, Any] = {
    "fig1": {"max_difference_mm": 45.5, "max_error_pct": 54.1},
    "table4": {
        "scales": [1, 2, 3, 4],
        "delays_ms": [2, 4, 8],
        "ductility": {
            "2": [1.111, 2.620, 4.751, 8.430],
            "4": [1.142, 2.675, 4.827, 8.532],
            "8": [1.209, 2.785, 5.035, 8.712],
        },
        "p_exceedance_pct": {
            "2": [26.00, 15.47, 5.80, 0.003],
            "4": [97.0, 74.80, 46.27, 4.15],
            "8": [99.99, 98.90, 91.33, 69.01],
        },
        "max_error_pct": {
            "2": [5.94, 4.08, 5.42, 2.41],
            "4": [12.99, 8.71, 11.54, 4.84],
            "8": [30.69, 18.92, 23.78, 9.63],
        },
        "max_error_range_pct": [2.41, 30.69],
    },
}

#: When a Table 4 cell of ours counts as the paper's: ductility within 15 %
#: (relative), MAX error within 30 % (relative) or 1.5 points, probability of
#: exceedance within 15 points.
TABLE4_TOLERANCE = {
    "ductility_rel": 0.15,
    "max_error_rel": 0.30,
    "max_error_abs": 1.5,
    "p_abs": 15.0,
}


def table4_agreement(cells: dict[str, dict[str, float | None]]) -> dict[str, Any]:
    """How many Table 4 cells of ours are within :data:`TABLE4_TOLERANCE` of the seed's.

    Parameters
    ----------
    cells : dict
        ``{"<scale>@<delay>ms": {"ductility": D, "max_error_pct": E,
        "p_exceedance_pct": P}}``; a missing or None quantity is not counted
        (and not compared).

    Returns
    -------
    dict
        ``within`` (per quantity, the count), ``compared`` (per quantity) and
        ``cells`` (per cell and quantity: the paper's value and whether ours is
        within tolerance).
    """
    paper, tol = PAPER["table4"], TABLE4_TOLERANCE
    keys = {
        "ductility": "ductility",
        "max_error_pct": "max_error_pct",
        "p_exceedance_pct": "p_exceedance_pct",
    }
    within = dict.fromkeys(keys, 0)
    compared = dict.fromkeys(keys, 0)
    detail: dict[str, Any] = {}
    for d in paper["delays_ms"]:
        for i, sc in enumerate(paper["scales"]):
            key = f"{sc:g}@{d:g}ms"
            ours = cells.get(key, {})
            detail[key] = {}
            for q in keys:
                ref = paper[q][f"{d:g}"][i]
                val = ours.get(q)
                if val is None or not math.isfinite(float(val)):
                    detail[key][q] = {"paper": ref, "ours": None, "within": None}
                    continue
                val = float(val)
                if q == "ductility":
                    ok = abs(val / ref - 1.0) <= tol["ductility_rel"]
                elif q == "max_error_pct":
                    ok = abs(val - ref) <= max(tol["max_error_abs"], tol["max_error_rel"] * ref)
                else:
                    ok = abs(val - ref) <= tol["p_abs"]
                compared[q] += 1
                within[q] += int(ok)
                detail[key][q] = {"paper": ref, "ours": _r(val, 4), "within": bool(ok)}
    return {"within": within, "compared": compared, "cells": detail}


#: Quick variant: 8 far-field components instead of 44.
QUICK_MOTIONS = "farfield/1,farfield/2,farfield/3,farfield/4"
_FIG1_DT = 1.0 / 1024.0
_T4_MOTION = "nearfield/15/b"
_FIG6_MOTION = "farfield/2/b"  # Northridge, Canyon Country-WLC LOS270, 0.48 g
_T4_DELAYS_S = (0.002, 0.004, 0.008)
_T4_SCALES = (1.0, 2.0, 3.0, 4.0)


@dataclass(frozen=True)
class Experiment:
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


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment(
        "figs3_4",
        "paper-fig3-4-linear.toml",
        "Figs. 3-4",
        by=("natural_frequency",),
        quick={"motions": [QUICK_MOTIONS]},
    ),
    Experiment(
        "fig6",
        "paper-fig6-sweep.toml",
        "Fig. 6",
        by=("natural_frequency",),
        quick={"probe_delays": ["2ms", "4ms", "6ms", "8ms", "10ms"]},
    ),
    Experiment(
        "figs7_10",
        "paper-fig7-10-degradation.toml",
        "Figs. 7-10",
        by=("preset",),
        quick={"motions": [QUICK_MOTIONS]},
    ),
    Experiment(
        "fig11",
        "paper-fig11-frequency.toml",
        "Fig. 11",
        by=("natural_frequency",),
        quick={"motions": [QUICK_MOTIONS], "frequencies": [1.0, 3.0, 5.0]},
    ),
    Experiment(
        "fig12",
        "paper-fig12-ductility.toml",
        "Fig. 12",
        ductility_bins=(1.0, 2.0, 4.0, 8.0),
        quick={"motions": [QUICK_MOTIONS]},
    ),
    Experiment("table4", "paper-table4.toml", "Table 4", report=False),
)


def studies_dir() -> Path:
    """The directory of the paper's study files (``orchestration/studies``).

    Searched in order: the source tree of an editable install, the working
    directory (a checkout), and ``<prefix>/share/rths/studies``, where a
    regular install (``pip install .``) puts a copy.
    """
    roots = (Path(__file__).resolve().parents[3], Path.cwd())
    candidates = [r / "orchestration" / "studies" for r in roots]
    candidates.append(Path(sys.prefix) / "share" / "rths" / "studies")
    for candidate in candidates:
        if any(candidate.glob("paper-*.toml")):
            return candidate
    raise RthsInputError(
        "cannot find the paper's study files (orchestration/studies/paper-*.toml): run from "
        "a checkout of rths or pass --studies DIR"
    )


# --------------------------------------------------------------------------- #
# Study files and their quick variants
# --------------------------------------------------------------------------- #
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


def load_experiment_study(exp: Experiment, quick: bool, directory: Path | None = None):
    """The validated study of ``exp``, in its quick variant if asked.

    The quick variant is the study file with the keys of ``exp.quick``
    replaced and ``-quick`` appended to the name, re-validated by
    :func:`rths.study.parse_study` (the study copy in the output directory is
    therefore the study that ran).
    """
    from ..batch.study import load_study, parse_study

    path = (directory or studies_dir()) / exp.file
    if not path.is_file():
        raise RthsInputError(
            f"study file not found: {path} (rths reproduce needs the source tree's "
            "orchestration/studies; pass --studies DIR)"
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


# --------------------------------------------------------------------------- #
# Helpers
# --------------------------------------------------------------------------- #
def _r(x: Any, nd: int = 4) -> float | None:
    """Round for the JSON document (None for missing/non-finite)."""
    if x is None:
        return None
    x = float(x)
    return round(x, nd) if math.isfinite(x) else None


def _groups(doc: dict[str, Any], column: str | None = None) -> dict[Any, dict[str, Any]]:
    """Fitted groups of a fits document keyed by the value of ``column``.

    With ``column=None`` the pooled group under key ``"all"``.
    """
    from ..stats import group_sort_key

    out: dict[Any, dict[str, Any]] = {}
    # reading order ("<1", "[1, 2)", ..., ">=8"), whatever the document's order
    groups = doc.get("groups", [])
    if column is not None:
        groups = sorted(groups, key=lambda g: group_sort_key(column, g["group"].get(column)))
    for g in groups:
        grp = g["group"]
        if column is None:
            if grp == {}:
                out["all"] = g
        elif set(grp) == {column}:
            out[grp[column]] = g
    return out


def _fit_summary(g: dict[str, Any]) -> dict[str, Any]:
    """Key numbers of one fitted group (delays in ms).

    ``sd_ms`` is the standard deviation of the fitted lognormal itself,
    ``exp(mu + sigma**2 / 2) * sqrt(exp(sigma**2) - 1)``: the width of the
    pdf as the seed's figures draw it, over the delay in ms.
    """
    gof = g.get("gof") or {}
    mu, sigma = float(g["mu"]), float(g["sigma"])
    sd = math.exp(mu + 0.5 * sigma * sigma) * math.sqrt(math.expm1(sigma * sigma))
    return {
        "n": int(g["n"]),
        "n_censored": int(g["n_censored"]),
        "median_ms": _r(1e3 * float(g["median_s"]), 3),
        "sd_ms": _r(1e3 * sd, 3),
        "mu": _r(g["mu"]),
        "sigma": _r(g["sigma"]),
        "gof_pvalue": _r(gof.get("pvalue"), 3),
    }


def solve_yield_displacement(
    ductility: float = 1.111,
    *,
    motion: str = _T4_MOTION,
    natural_frequency: float = 4.0,
    damping: float = 0.02,
    preset: str = "stiffness-significant",
    energy_normalisation: str = "model",
    overrides: dict[str, float] | None = None,
    pad_s: float = 0.0,
    duration_s: float | None = None,
    dt: float = _FIG1_DT,
) -> float:
    """u_y [m] for which the exact run of the unscaled motion has ``ductility``.

    Brent's method on ``peak|x_exact|(u) / u - ductility`` over
    ``u`` in [1e-4, 0.1] m, the upper end widened 4-fold at a time for soft
    structures (the ductility falls as u_y grows). ``pad_s`` appends seconds
    of zero acceleration; ``duration_s`` keeps only the record's first
    seconds.
    """
    from scipy.optimize import brentq

    ag = _acceleration(motion, 1.0, dt, pad_s, duration_s)

    def f(u: float) -> float:
        p = _prepared(
            ag, dt, natural_frequency, damping, preset, u, energy_normalisation, overrides
        )
        return p.exact.summary["peak_displacement"] / u - ductility

    hi = 0.1
    while f(hi) > 0.0 and hi < 100.0:  # soft structures (e.g. 4 rad/s) yield at more than 0.1 m
        hi *= 4.0
    return float(brentq(f, 1e-4, hi, xtol=1e-12))


def _acceleration(
    motion: str, scale: float, dt: float, pad_s: float = 0.0, duration_s: float | None = None
) -> np.ndarray:
    from ..motions import load_motion

    m = load_motion(motion)
    if scale != 1.0:
        m = m.scaled(scale)
    ag = m.resampled(dt).acceleration
    if duration_s is not None:  # the record's first duration_s seconds only
        ag = ag[: int(round(duration_s / dt)) + 1]
    if pad_s > 0:  # free vibration after the record
        ag = np.concatenate([ag, np.zeros(int(round(pad_s / dt)))])
    return ag


def _prepared(ag, dt, f, zeta, preset, uy, norm, overrides=None, engine="native"):
    from ..simulation.run import Specimen, Structure, prepare

    spec = Specimen(
        preset=preset,
        overrides=dict(overrides or {}),
        yield_displacement=uy,
        energy_normalisation=norm,
    )
    return prepare(ag, dt, Structure(f, zeta), spec, "CR", engine)


# --------------------------------------------------------------------------- #
# Fig. 1
# --------------------------------------------------------------------------- #
def fig1(out: Path, engine: str = "native", motions: str = "farfield") -> dict[str, Any]:
    """Fig. 1: linear 2 Hz, 2 % damping, 2 ms; rank the records against the seed.

    Every component is run unscaled and FEMA-normalised; the score is the sum
    of the relative differences to the seed's 45.5 mm and 54.1 %. The best
    candidate and ``farfield/2/b`` (whose exact peak matches the seed's
    implied 45.5 / 0.541 = 84.1 mm) are drawn.
    """
    from ..motions import fema_normalized, load_motion, resolve_suite
    from ..report.labels import motion_label
    from ..report.runplots import save_run_figure
    from ..simulation.engines import get_engine
    from ..simulation.run import Actuator, Specimen, Structure, simulate

    out.mkdir(parents=True, exist_ok=True)
    eng = get_engine(engine)
    structure, specimen, act = Structure(2.0, 0.02), Specimen("linear"), Actuator(delay=0.002)
    paper = PAPER["fig1"]
    cands = []
    for mid in resolve_suite(motions):
        m0 = load_motion(mid)
        for norm in (False, True):
            m = fema_normalized(m0) if norm else m0
            s = simulate(m, structure, specimen, act, dt=_FIG1_DT, engine=eng).summary
            diff_mm = 1e3 * s.max_error_pct / 100.0 * s.exact_peak_displacement
            score = abs(diff_mm / paper["max_difference_mm"] - 1) + abs(
                s.max_error_pct / paper["max_error_pct"] - 1
            )
            cands.append(
                {
                    "motion": mid,
                    "fema_normalized": norm,
                    "max_difference_mm": _r(diff_mm, 2),
                    "max_error_pct": _r(s.max_error_pct, 2),
                    "exact_peak_mm": _r(1e3 * s.exact_peak_displacement, 2),
                    "score": _r(score, 4),
                }
            )
    cands.sort(key=lambda c: c["score"])
    drawn = [cands[0]] + [
        c for c in cands if c["motion"] == _FIG6_MOTION and not c["fema_normalized"]
    ]
    figures = []
    for c in drawn[:2]:
        m = load_motion(c["motion"])
        m = fema_normalized(m) if c["fema_normalized"] else m
        res = simulate(m, structure, specimen, act, dt=_FIG1_DT, engine=eng, history=True)
        tag = c["motion"].replace("/", "-") + ("-fema" if c["fema_normalized"] else "")
        p = out / f"fig1_{tag}.png"
        record = motion_label(m.metadata, c["motion"])
        record += ", FEMA P695 normalised" if c["fema_normalized"] else ""
        title = f"{record}\nf = 2 Hz, damping 2 %, linear, actuator delay 2 ms"
        save_run_figure(p, res.history, res.summary, title)
        figures.append(str(p.relative_to(out.parent)))
    doc = {
        "paper": paper,
        "best": cands[0],
        "farfield_2_b": next((c for c in drawn[1:]), None),
        "top5": cands[:5],
        "figures": figures,
    }
    (out / "fig1.json").write_text(json.dumps({**doc, "all": cands}, indent=2), encoding="utf-8")
    return doc


#: Fig. 2 panels: (title, preset, Bouc-Wen overrides).
FIG2_SPECIMENS = (
    ("no degradation (none)", "none", {}),
    ("stiffness-significant", "stiffness-significant", {}),
    ("strength-significant", "strength-significant", {}),
    # no Table-2 case pinches (p = 0 keeps the slip at 0): p = 1 switches it on
    ("pinching (none, p = 1)", "none", {"p": 1.0}),
)


#: Fig. 2 strength ratio: deep enough into yielding for degradation to show.
_FIG2_R = 8.0


def fig2(out: Path, engine: str = "native") -> dict[str, Any]:
    """Fig. 2: hysteresis of the generalized Bouc-Wen specimen, exact runs.

    The Fig. 6 record (``farfield/2/b``) on the 1 Hz, 2 % structure with
    R = 8, once per degradation case and once with pinching; the ductility
    demand and dissipated energy of each panel go to ``fig2.json``.
    """
    from ..motions import load_motion
    from ..report.runplots import save_hysteresis_figure
    from ..simulation.engines import get_engine
    from ..simulation.run import Actuator, Specimen, Structure, simulate

    out.mkdir(parents=True, exist_ok=True)
    eng = get_engine(engine)
    motion = load_motion(_FIG6_MOTION)
    loops, panels = {}, {}
    for label, preset, ov in FIG2_SPECIMENS:
        spec = Specimen(preset, overrides=dict(ov), strength_ratio=_FIG2_R)
        res = simulate(
            motion, Structure(1.0, 0.02), spec, Actuator(), dt=_FIG1_DT, engine=eng, history=True
        )
        s = res.summary
        loops[label] = (res.history, s.yield_displacement)
        panels[label] = {
            "preset": preset,
            "overrides": dict(ov),
            "yield_displacement_mm": _r(1e3 * s.yield_displacement, 3),
            "ductility": _r(s.exact_ductility, 3),
            "hysteretic_energy_J": _r(s.exact_hysteretic_energy, 4),
            "peak_restoring_force_N": _r(float(np.abs(res.history["restoring_force"]).max()), 4),
        }
    path = out / "fig2_hysteresis.png"
    save_hysteresis_figure(
        path, loops, f"{_FIG6_MOTION}, 1 Hz, 2 % damping, R = {_FIG2_R:g}: exact runs (no delay)"
    )
    doc = {"motion": _FIG6_MOTION, "panels": panels, "figure": str(path.relative_to(out.parent))}
    (out / "fig2.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    return doc


# --------------------------------------------------------------------------- #
# Per-study numbers
# --------------------------------------------------------------------------- #
def _fig6_numbers(rows: pd.DataFrame, out: Path) -> dict[str, Any]:
    """MAX error vs delay per frequency (component b, PGA 0.48 g) and the figure."""
    from ..motions import load_motion
    from ..report import probe_columns
    from ..report.labels import motion_label
    from ..report.runplots import save_delay_sweep_figure

    probes = probe_columns(rows.columns)
    curves_doc: dict[str, dict[str, Any]] = {}
    for comp in ("b", "a"):
        sub = rows.loc[rows["record_id"] == f"farfield/2/{comp}"]
        curves: dict[float, list] = {}
        for _, r in sub.sort_values("natural_frequency").iterrows():
            pts = [(d, float(r[c])) for d, c in probes.items()]
            curves[float(r["natural_frequency"])] = [(d, e, math.isfinite(e), None) for d, e in pts]
        if not curves:
            continue
        p = out / f"fig6_farfield-2-{comp}.png"
        record = motion_label(load_motion(f"farfield/2/{comp}").metadata, f"farfield/2/{comp}")
        title = f"{record}\ndamping 2 %, Bouc-Wen none (no degradation), R = 4"
        save_delay_sweep_figure(p, curves, title)
        delays_ms = [round(1e3 * d, 6) for d in probes]
        errs = {f"{f:g}": [_r(e, 2) for _, e, _, _ in pts] for f, pts in curves.items()}
        freqs = sorted(curves)
        mono = [
            all(curves[freqs[i + 1]][k][1] >= curves[freqs[i]][k][1] for i in range(len(freqs) - 1))
            for k in range(len(delays_ms))
        ]
        curves_doc[comp] = {
            "delays_ms": delays_ms,
            "max_error_pct": errs,
            "grows_with_frequency_at_delay": mono,
            "figure": str(p.relative_to(out)),
        }
    return curves_doc


def _convention_sweep(out: Path, quick: bool) -> list[dict[str, Any]]:
    """Table 4 under other conventions, each with u_y re-solved for ductility 1.111.

    Measures how far each choice moves our Table 4 towards the seed's (its
    36 cells, :data:`PAPER`): the energy normalisation of eq. (3), the
    damping, the delay model, the record's duration and component, and the
    stiffness degradation level.
    """
    base = {"energy_normalisation": "model", "damping": 0.02, "actuator": "pure-delay"}
    configs: list[dict[str, Any]] = []
    for norm in ("model", "dimensionless"):
        for zeta in (0.02, 0.05):
            for act in ("pure-delay", "first-order-lag"):
                configs.append({"energy_normalisation": norm, "damping": zeta, "actuator": act})
    configs.append({**base, "pad_s": 10.0})
    configs.append({**base, "duration_s": 5.0})  # the strong motion only
    # the other horizontal component of Gazli-Karakyr (PGA 0.60 g; GAZ_267 has 0.71 g)
    configs.append({**base, "motion": "nearfield/15/a"})
    # Table 2's slight and moderate stiffness degradation rates (significant is 9)
    levels = (2.0, 6.0) if not quick else (2.0,)
    for de in (0.0, *levels):
        configs.append({**base, "delta_eta": de})
    rows = []
    for c in configs:
        ov = {"delta_eta": c["delta_eta"]} if "delta_eta" in c else None
        cells = _table4_cells(
            damping=c["damping"],
            energy_normalisation=c["energy_normalisation"],
            actuator=c["actuator"],
            overrides=ov,
            pad_s=c.get("pad_s", 0.0),
            duration_s=c.get("duration_s"),
            motion=c.get("motion", _T4_MOTION),
        )
        rows.append(
            {
                **{k: c[k] for k in ("energy_normalisation", "damping", "actuator")},
                "pad_s": c.get("pad_s", 0.0),
                "duration_s": c.get("duration_s"),
                "motion": c.get("motion", _T4_MOTION),
                "delta_eta": c.get("delta_eta", 9.0),
                **cells,
            }
        )
    _write_table(
        out,
        "conventions",
        [
            {
                "energy normalisation": r["energy_normalisation"],
                "damping ratio [%]": 100 * r["damping"],
                "actuator": r["actuator"],
                "record": r["motion"],
                "zero padding [s]": r["pad_s"],
                "duration [s]": "record" if r["duration_s"] is None else r["duration_s"],
                "delta_eta": r["delta_eta"],
                **_cells_columns(r, scale1_errors_only=True),
            }
            for r in rows
        ],
        title="Table 4 under other conventions (4 Hz, Gazli-Karakyr, Table-2 significant "
        "stiffness degradation unless a column says otherwise)",
        note=_TABLE4_SCAN_NOTE,
    )
    return rows


_TABLE4_SCAN_NOTE = (
    "Each row re-solves the yield displacement u_y so that the exact run at scale 1 has the "
    "seed's ductility demand 1.111. Ductility demands are of the exact (zero-delay) run; the "
    "MAX errors are of the runs with 2, 4 and 8 ms of pure delay. The doubling exponent is the "
    "mean log2 ratio of the MAX error per doubling of the delay (1: proportional to the delay). "
    "The last two columns count the seed's Table 4 cells matched, read from the delayed runs: "
    "ductility within 15 %, MAX error within 30 % or 1.5 points."
)


def _cells_columns(r: dict[str, Any], scale1_errors_only: bool = False) -> dict[str, Any]:
    """The table columns of one :func:`_table4_cells` result, with readable names."""
    errors = {
        k: v for k, v in r["max_error_pct"].items() if not scale1_errors_only or k.startswith("1@")
    }
    return {
        "u_y [mm]": round(1e3 * r["yield_displacement_m"], 3),
        **{f"ductility, scale {k}, no delay": v for k, v in r["ductility"].items()},
        **{f"stiffness divisor eta at the end, scale {k}": v for k, v in r["eta_end"].items()},
        **{
            f"MAX error [%], scale {k.split('@')[0]}, {k.split('@')[1].replace('ms', ' ms')}": v
            for k, v in errors.items()
        },
        "MAX error min [%]": r["max_error_min_pct"],
        "MAX error max [%]": r["max_error_max_pct"],
        "doubling exponent": r["doubling_exponent"],
        "ductility cells within 15 % (of 12)": r["ductility_within"],
        "MAX error cells within tolerance (of 12)": r["max_error_within"],
    }


def _write_table(
    out: Path,
    stem: str,
    records: list[dict[str, Any]],
    title: str = "",
    note: str = "",
    label_columns: Sequence[str] = (),
) -> None:
    """``out/<stem>.csv`` and ``out/<stem>.md`` (with a title and a note) of the same records.

    The CSV has every column; the Markdown splits the per-scale columns
    (``"<quantity>, scale <s>[, <what>]"``) into a second table with one row
    per case and scale, so that neither table is ~30 columns wide. Cases are
    numbered in both, and ``label_columns`` are repeated in the second.
    """
    df = pd.DataFrame(records)
    df.to_csv(out / f"{stem}.csv", index=False)
    head = f"# {title}\n\n" if title else ""
    tail = f"\n{note}\n" if note else ""
    per_scale = {c: m for c in df.columns if (m := _SCALE_COLUMN.match(str(c)))}
    if not per_scale:
        (out / f"{stem}.md").write_text(head + _md_table(df) + tail, encoding="utf-8")
        return
    cases = pd.Series(range(1, len(df) + 1), index=df.index, name="case")
    main = pd.concat([cases, df.drop(columns=list(per_scale))], axis=1)
    long = []
    for (_, r), case in zip(df.iterrows(), cases, strict=True):
        for s in dict.fromkeys(m["scale"] for m in per_scale.values()):
            rec: dict[str, Any] = {"case": case, **{c: r[c] for c in label_columns}}
            rec["records × scale"] = float(s)
            for c, m in per_scale.items():
                if m["scale"] == s:
                    what = m["what"]
                    q = m["quantity"] + (
                        "" if not what else f" at {what}" if what.endswith("ms") else f" ({what})"
                    )
                    rec[q] = r[c]
            long.append(rec)
    body = (
        _md_table(main)
        + "\n## Per ground-motion scale, case by case\n\n"
        + _md_table(pd.DataFrame(long))
    )
    (out / f"{stem}.md").write_text(head + body + tail, encoding="utf-8")


_SCALE_COLUMN = re.compile(r"^(?P<quantity>.+?), scale (?P<scale>[0-9.]+)(?:, (?P<what>.+))?$")


def _table4_cells(
    natural_frequency: float = 4.0,
    damping: float = 0.02,
    energy_normalisation: str = "model",
    actuator: str = "pure-delay",
    overrides: dict[str, float] | None = None,
    pad_s: float = 0.0,
    duration_s: float | None = None,
    motion: str = _T4_MOTION,
) -> dict[str, Any]:
    """Table 4 (Gazli x 1-4, stiffness-significant) of one convention, native engine.

    u_y is re-solved so that the exact run at scale 1 gives the seed's
    ductility 1.111. Each cell is then read the seed's way, from the run with
    that delay: its ductility demand and its MAX error, and both are compared
    with the seed's (:func:`table4_agreement`).
    """
    from ..physics.boucwen import preset_parameters
    from ..simulation.run import Actuator

    uy = solve_yield_displacement(
        PAPER["table4"]["ductility"]["2"][0],
        motion=motion,
        natural_frequency=natural_frequency,
        damping=damping,
        energy_normalisation=energy_normalisation,
        overrides=overrides,
        pad_s=pad_s,
        duration_s=duration_s,
    )
    delta_eta = preset_parameters("stiffness-significant", overrides).delta_eta
    duct, err, eta, cells = {}, {}, {}, {}
    for s in _T4_SCALES:
        ag = _acceleration(motion, s, _FIG1_DT, pad_s, duration_s)
        p = _prepared(
            ag, _FIG1_DT, natural_frequency, damping, "stiffness-significant", uy,
            energy_normalisation, overrides,
        )  # fmt: skip
        duct[f"{s:g}"] = p.exact.summary["peak_displacement"] / uy
        # stiffness degradation eta = 1 + delta_eta * eps at the end of the exact run
        eta[f"{s:g}"] = 1.0 + delta_eta * p.exact.summary["energy_state"]
        for d in _T4_DELAYS_S:
            summ, _ = p.run(Actuator(delay=d, model=actuator))
            key = f"{s:g}@{1e3 * d:g}ms"
            err[key] = summ.max_error_pct
            cells[key] = {"ductility": summ.ductility, "max_error_pct": summ.max_error_pct}
    e = np.array(list(err.values()))
    # log2 of the error ratio per doubling of the delay (1 = proportional to the delay)
    growth = [
        math.log2(err[f"{s:g}@{2 * a:g}ms"] / err[f"{s:g}@{a:g}ms"])
        for s in _T4_SCALES
        for a in (2, 4)
    ]
    agreement = table4_agreement(cells)
    lo, hi = PAPER["table4"]["max_error_range_pct"]
    return {
        "yield_displacement_m": _r(uy, 6),
        "ductility": {k: _r(v, 2) for k, v in duct.items()},
        "ductility_delayed": {k: _r(c["ductility"], 2) for k, c in cells.items()},
        "eta_end": {k: _r(v, 2) for k, v in eta.items()},
        "max_error_pct": {k: _r(v, 1) for k, v in err.items()},
        "max_error_min_pct": _r(e.min(), 1),
        "max_error_max_pct": _r(e.max(), 1),
        "doubling_exponent": _r(float(np.mean(growth)), 2),
        "ductility_within": agreement["within"]["ductility"],
        "max_error_within": agreement["within"]["max_error_pct"],
        # mean |ln| distance of our [min, max] MAX error to the seed's [2.41, 30.69] %
        "max_error_log_dev": _r(
            0.5 * (abs(math.log(max(e.min(), 1e-9) / lo)) + abs(math.log(e.max() / hi))), 3
        ),
    }


#: (natural frequency [Hz], damping ratio) of the Table 4 structure scan:
#: 4 rad/s (the seed's "4" read as a circular frequency) at 2 and 5 %, 1-4 Hz
#: at the seed's 2 % damping, then 4 Hz with 10 and 20 % damping.
T4_SCAN = (
    (4.0 / (2.0 * math.pi), 0.02),
    (4.0 / (2.0 * math.pi), 0.05),
    (1.0, 0.02),
    (1.5, 0.02),
    (2.0, 0.02),
    (3.0, 0.02),
    (4.0, 0.02),
    (4.0, 0.10),
    (4.0, 0.20),
)


def _structure_label(row: dict[str, Any]) -> str:
    """ "4 Hz, 2 %": the name of a structure-scan row."""
    return f"{row['natural_frequency_hz']:g} Hz, {100 * row['damping']:g} %"


def _structure_scan(out: Path) -> list[dict[str, Any]]:
    """Table 4 for other structures (f, zeta), with the linear stability limit.

    The seed's Table 4 errors (a few %, about doubling with the delay) need a
    delayed elastic range that is stable or nearly so; at 2 % damping a pure
    delay destabilises a 4 Hz SDOF from 1.59 ms. The scan shows which
    structures give the seed's pattern.
    """
    from ..simulation.criticaldelay import stability_limit_delay

    rows = []
    for f, zeta in T4_SCAN:
        cells = _table4_cells(natural_frequency=f, damping=zeta)
        rows.append(
            {
                "natural_frequency_hz": _r(f, 4),
                "omega_rad_s": _r(2.0 * math.pi * f, 3),
                "damping": zeta,
                "stability_limit_delay_ms": _r(1e3 * stability_limit_delay(f, zeta), 3),
                **cells,
            }
        )
    _write_table(
        out,
        "table4_structure",
        [
            {
                "natural frequency [Hz]": r["natural_frequency_hz"],
                "omega [rad/s]": r["omega_rad_s"],
                "damping ratio [%]": 100 * r["damping"],
                "tau* [ms]": r["stability_limit_delay_ms"],
                **_cells_columns(r),
            }
            for r in rows
        ],
        title="Table 4 for other structures (Gazli-Karakyr x 1-4, Table-2 significant "
        "stiffness degradation), beside each structure's delay stability limit tau*",
        label_columns=("natural frequency [Hz]", "damping ratio [%]"),
        note="tau* is the smallest pure delay at which the delayed linear SDOF of that "
        "frequency and damping loses stability (rths.criticaldelay.stability_limit_delay). "
        + _TABLE4_SCAN_NOTE,
    )
    return rows


def _md_table(df: pd.DataFrame) -> str:
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(_cell(v) for v in r.to_list()) + " |")
    return "\n".join(lines) + "\n"


def _cell(v: Any) -> str:
    from ..report.labels import format_value

    if isinstance(v, float):
        return format_value(v, sig=4)  # "1332", not "1.332e+03"; "–" if missing
    if v is None:
        return "–"
    return str(v)


def _table4(rows: pd.DataFrame, fits_doc: dict[str, Any], out: Path) -> dict[str, Any]:
    """Our Table 4 from the Gazli study, cell by cell against the seed's.

    Writes ``table4.csv`` (ours) and ``table4.md`` (ours, then the 36 cells
    beside the seed's with the count within :data:`TABLE4_TOLERANCE`).
    """
    from ..report import table4, table4_table

    t4 = table4(rows, fits_doc, list(_T4_DELAYS_S))
    t4.to_csv(out / "table4.csv", index=False)
    tab = table4_table(t4)
    scales = t4.attrs["scales"]
    doc: dict[str, Any] = {
        "p_source": t4.attrs["p_source"],
        "ductility_source": t4.attrs["ductility_source"],
        "cells": {},
    }
    names = {
        "ductility demand": "ductility",
        "probability of exceedance": "p_exceedance_pct",
        "MAX error [%]": "max_error_pct",
    }
    for _, r in t4.iterrows():
        q = names[r["quantity"]]
        for s in scales:
            v = r[f"scale_{s:g}"]
            if q == "p_exceedance_pct":
                v = 100.0 * v
            key = f"{s:g}@{r['delay_ms']:g}ms"
            doc["cells"].setdefault(key, {})[q] = _r(v, 4 if q == "p_exceedance_pct" else 3)
    agreement = table4_agreement(doc["cells"])
    doc["within"] = agreement["within"]
    doc["compared"] = agreement["compared"]
    doc["paper"] = PAPER["table4"]
    (out / "table4.md").write_text(
        f"# {tab.title}\n\n{tab.to_markdown()}\n{tab.note}\n\n" + _table4_side_by_side(agreement),
        encoding="utf-8",
    )
    return doc


def _table4_side_by_side(agreement: dict[str, Any]) -> str:
    """The 36 cells of the seed's Table 4 beside ours, with the counts within tolerance."""
    tol = TABLE4_TOLERANCE
    label = {
        "ductility": "ductility demand [-]",
        "p_exceedance_pct": "P(MAX error > 10 %) [%]",
        "max_error_pct": "MAX error [%]",
    }
    w, c = agreement["within"], agreement["compared"]
    total = sum(w.values())
    lines = [
        "## The seed's Table 4 beside ours, cell by cell",
        "",
        f"**{total} of 36 cells within tolerance**: ductility {w['ductility']} of "
        f"{c['ductility']} (within {100 * tol['ductility_rel']:g} %), MAX error "
        f"{w['max_error_pct']} of {c['max_error_pct']} (within {100 * tol['max_error_rel']:g} % "
        f"or {tol['max_error_abs']:g} points), probability of exceedance "
        f"{w['p_exceedance_pct']} of {c['p_exceedance_pct']} (within {tol['p_abs']:g} points).",
        "",
        "| delay [ms] | scale | quantity | seed | rths | within |",
        "|---|---|---|---|---|---|",
    ]
    for key, cell in agreement["cells"].items():
        scale, delay = key.split("@")
        for q in ("ductility", "p_exceedance_pct", "max_error_pct"):
            v = cell[q]
            ours = "–" if v["ours"] is None else f"{v['ours']:.4g}"
            mark = {True: "yes", False: "no", None: "–"}[v["within"]]
            lines.append(
                f"| {delay.removesuffix('ms')} | {scale} | {label[q]} | {v['paper']:g} | "
                f"{ours} | {mark} |"
            )
    return "\n".join(lines) + "\n"


def _increasing_by_bin(values: dict[str, float]) -> bool:
    """Whether values keyed by ductility-bin labels ("<1", "[1, 2)", ">=8") increase."""
    from ..stats import ductility_bin_range

    def lower(label: str) -> float:
        lo = ductility_bin_range(label)[0]
        return -math.inf if lo is None else lo

    v = [values[k] for k in sorted(values, key=lower)]
    return all(a < b for a, b in zip(v, v[1:], strict=False))


def _checks(res: dict[str, Any]) -> dict[str, Any]:
    """The seed's qualitative conclusions, tested on our numbers."""
    chk: dict[str, Any] = {}
    f6 = res.get("fig6", {}).get("curves", {}).get("b")
    if f6:
        e = np.array([f6["max_error_pct"][f] for f in sorted(f6["max_error_pct"], key=float)])
        # e[i, k]: frequency i (ascending), delay k
        chk["fig6_max_error_grows_with_frequency"] = {
            "monotone_at_every_delay": all(f6["grows_with_frequency_at_delay"]),
            "fraction_of_adjacent_pairs_growing": _r(np.mean(np.diff(e, axis=0) >= 0), 3),
            "highest_over_lowest_at_every_delay": bool(np.all(e[-1] > e[0])),
        }
    deg = res.get("figs7_10", {}).get("by_preset", {})
    if deg:
        med = {k: v["median_ms"] for k, v in deg.items()}
        stiff = [med.get(k) for k in ("none", *(f"stiffness-{x}" for x in _LEVELS))]
        stren = [med.get(k) for k in ("none", *(f"strength-{x}" for x in _LEVELS))]
        chk["stiffness_degradation_shifts_to_smaller_delays"] = {
            "medians_ms": stiff,
            "monotone_decreasing": all(a > b for a, b in zip(stiff, stiff[1:], strict=False)),
            "every_level_below_none": all(x < stiff[0] for x in stiff[1:]),
        }
        chk["strength_degradation_almost_unchanged"] = {
            "medians_ms": stren,
            "max_relative_change": _r(max(abs(x / stren[0] - 1) for x in stren[1:]), 3),
            "every_level_above_none": all(x > stren[0] for x in stren[1:]),
        }
    for key, col in (("fig11", "by_frequency"), ("figs3_4", "by_frequency")):
        g = res.get(key, {}).get(col, {})
        if len(g) >= 2:
            fs = sorted(g, key=float)
            med = [g[f]["median_ms"] for f in fs]
            sig = [g[f]["sigma"] for f in fs]
            sd = [g[f]["sd_ms"] for f in fs]
            chk[f"{key}_higher_frequency_smaller_median_and_spread"] = {
                "frequencies": [float(f) for f in fs],
                "medians_ms": med,
                "sigmas": sig,
                "sds_ms": sd,
                "median_decreasing": all(a > b for a, b in zip(med, med[1:], strict=False)),
                # the spread of ln(tau), and the spread of tau in ms (the pdf's width)
                "sigma_decreasing": all(a > b for a, b in zip(sig, sig[1:], strict=False)),
                "sd_decreasing": all(a > b for a, b in zip(sd, sd[1:], strict=False)),
                "highest_below_lowest": med[-1] < med[0],
            }
    reg = res.get("fig12", {}).get("regression")
    if reg:
        bins = res["fig12"].get("by_ductility_bin", {})
        chk["higher_ductility_larger_delays"] = {
            "ln_ductility_coefficient": reg["coefficients"].get("ln_ductility"),
            "positive": (reg["coefficients"].get("ln_ductility") or 0) > 0,
            "bin_medians_ms": {k: v["median_ms"] for k, v in bins.items()},
            "bin_sigmas": {k: v["sigma"] for k, v in bins.items()},
            "bin_sds_ms": {k: v["sd_ms"] for k, v in bins.items()},
            # the pdf widens (in ms) from each ductility bin to the next
            "sd_increasing": _increasing_by_bin({k: v["sd_ms"] for k, v in bins.items()}),
        }
    pv = []
    for key in ("figs3_4", "figs7_10", "fig11", "fig12"):
        for sub in res.get(key, {}).values():
            if isinstance(sub, dict):
                pv += [
                    v["gof_pvalue"]
                    for v in sub.values()
                    if isinstance(v, dict) and v.get("gof_pvalue") is not None
                ]
    if pv:
        chk["lognormal_gof_pass_5pct"] = {
            "groups": len(pv),
            "passing": int(sum(p >= 0.05 for p in pv)),
            "min_pvalue": _r(min(pv), 3),
        }
    f2 = res.get("fig2", {}).get("panels")
    if f2:
        none, stiff, strength, pinch = (f2[label] for label, _, _ in FIG2_SPECIMENS)
        chk["fig2_model_features"] = {
            # softer reloading lets the stiffness-degrading specimen travel further
            "stiffness_degradation_raises_ductility": stiff["ductility"] > none["ductility"],
            "strength_degradation_lowers_peak_force": strength["peak_restoring_force_N"]
            < none["peak_restoring_force_N"],
            "pinching_lowers_dissipated_energy": pinch["hysteretic_energy_J"]
            < none["hysteretic_energy_J"],
        }
    scan = res.get("table4_structure")
    if scan:
        # the seed's MAX errors (<= 31 %, doubling with the delay) need a delay margin:
        # which scanned structures match the most of its cells, and how far is the stated one?
        stated = next(r for r in scan if r["natural_frequency_hz"] == 4.0 and r["damping"] == 0.02)
        ranked = sorted(
            scan, key=lambda r: (-(r["ductility_within"] + r["max_error_within"]), r["damping"])
        )
        chk["table4_needs_a_delay_margin"] = {
            "stated_stability_limit_ms": stated["stability_limit_delay_ms"],
            "stated_unstable_at_every_delay": stated["stability_limit_delay_ms"]
            < 1e3 * min(_T4_DELAYS_S),
            "stated_cells_within": [stated["ductility_within"], stated["max_error_within"]],
            "best_structure": _structure_label(ranked[0]),
            "best_cells_within": [ranked[0]["ductility_within"], ranked[0]["max_error_within"]],
            "best_stability_limit_ms": ranked[0]["stability_limit_delay_ms"],
        }
    t4 = res.get("table4")
    if t4:
        cells = t4["cells"]
        chk["table4_ductility_rises_with_scale"] = all(
            cells[f"{s:g}@{1e3 * d:g}ms"]["ductility"] < cells[f"{t:g}@{1e3 * d:g}ms"]["ductility"]
            for d in _T4_DELAYS_S
            for s, t in zip(_T4_SCALES, _T4_SCALES[1:], strict=False)
        )
    return chk


_LEVELS = ("slight", "moderate", "significant")


def _study_numbers(exp: Experiment, rows: pd.DataFrame, doc: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {"all": _fit_summary(_groups(doc)["all"])} if _groups(doc) else {}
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
        reg = doc.get("ductility_regression")
        if reg:
            out["regression"] = {
                "coefficients": {k: _r(v) for k, v in reg["coefficients"].items()},
                "sigma": _r(reg["sigma"]),
                "n": reg["n"],
                "n_censored": reg["n_censored"],
                "ductility_range": [_r(x, 3) for x in reg["ductility_range"]],
            }
        d = pd.to_numeric(rows["ductility"], errors="coerce")
        out["ductility_by_scale"] = {
            f"{s:g}": _r(d[rows["scale"] == s].median(), 3) for s in sorted(rows["scale"].unique())
        }
    return out


# --------------------------------------------------------------------------- #
# The driver
# --------------------------------------------------------------------------- #
def reproduce(
    out: str | Path,
    *,
    quick: bool = False,
    engine: str = "native",
    workers: int | None = None,
    studies: str | Path | None = None,
    only: Sequence[str] | None = None,
    report_formats: str = "md,html,latex,csv",
    progress: bool = False,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run every experiment of the seed and write ``DIR/reproduction.json``.

    Parameters
    ----------
    out : str or Path
        Output directory (created; re-running into it resumes the studies).
    quick : bool
        The reduced variant (see the module docstring).
    engine : {"native", "fmu"}
        Engine of the studies and of Fig. 1 (the convention sweep is native).
    workers : int, optional
        Local worker processes per study (default ``os.cpu_count()``).
    studies : str or Path, optional
        Directory of the ``paper-*.toml`` files (default :func:`studies_dir`).
    only : sequence of str, optional
        Keys of :data:`EXPERIMENTS` (plus ``fig1``, ``fig2``, ``conventions``) to run;
        default all. Table 4 needs ``fig12``.
    report_formats : str
        Formats of the per-study reports (:func:`rths.report.build_report`).
    progress : bool
        Progress bars of the studies.
    log : callable
        Receives one line per finished step (with its elapsed time).

    Returns
    -------
    dict
        The ``reproduction.json`` document.
    """
    from ..batch.orchestration import run_study
    from ..report import build_report
    from ..stats import fit_results, load_results, write_fits

    check_engine(engine, "--engine")
    keys = {e.key for e in EXPERIMENTS} | {"fig1", "fig2", "conventions"}
    wanted = set(only) if only else keys
    if wanted - keys:
        raise RthsInputError(f"unknown experiments {sorted(wanted - keys)}; known: {sorted(keys)}")
    if "table4" in wanted:
        wanted.add("fig12")  # its ductility regression gives Table 4's probabilities
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    sdir = Path(studies) if studies is not None else None
    n_resamples = 200 if quick else 2000
    t_all = time.perf_counter()
    res: dict[str, Any] = {
        "format": "rths-reproduction",
        "format_version": 1,
        "variant": "quick" if quick else "full",
        "engine": engine,
        "rths_version": __version__,
        "timings_s": {},
        "studies": {},
    }
    fits: dict[str, dict[str, Any]] = {}
    rows_of: dict[str, pd.DataFrame] = {}
    for exp in EXPERIMENTS:
        if exp.key not in wanted:
            continue
        t0 = time.perf_counter()
        study = load_experiment_study(exp, quick, sdir)
        sd = root / study.name
        rep = run_study(study, sd, engine=engine, workers=workers, progress=progress)
        if rep.status != "complete" or rep.errors:
            raise RthsInputError(
                f"study {study.name} did not complete ({rep.status}, {rep.errors} errors): "
                + "; ".join(rep.error_samples)
            )
        t_study = time.perf_counter() - t0
        rows, excluded = load_results(sd / "results.parquet")
        rows_of[exp.key] = rows
        entry: dict[str, Any] = {
            "figures": exp.figures,
            "dir": study.name,
            "tasks": rep.task_count,
            "ran": rep.ran,
            "study_s": _r(t_study, 1),
        }
        if exp.key != "table4":
            doc = fit_results(
                rows,
                by=exp.by,
                ductility_bins=exp.ductility_bins,
                n_resamples=n_resamples,
                source=str(sd / "results.parquet"),
                excluded=excluded,
            )
            write_fits(doc, sd / "fits.json")
            fits[exp.key] = doc
            res[exp.key] = _study_numbers(exp, rows, doc)
            if exp.report:
                build_report(sd, formats=report_formats, n_resamples=n_resamples)
                entry["report"] = f"{study.name}/report/report.md"
            if exp.key == "fig6":
                res["fig6"]["curves"] = _fig6_numbers(pd.read_parquet(sd / "results.parquet"), root)
        else:
            raw = pd.read_parquet(sd / "results.parquet")
            res["table4"] = _table4(raw, fits["fig12"], root)
        entry["elapsed_s"] = _r(time.perf_counter() - t0, 1)
        res["studies"][exp.key] = entry
        res["timings_s"][exp.key] = entry["elapsed_s"]
        log(
            f"{study.name}: {rep.task_count} tasks ({rep.ran} run), study {t_study:.1f} s, "
            f"{'with Table 4' if exp.key == 'table4' else 'with fits and report'} "
            f"{entry['elapsed_s']:.1f} s"
        )
    if "fig1" in wanted:
        t0 = time.perf_counter()
        res["fig1"] = fig1(root / "fig1", engine, QUICK_MOTIONS if quick else "farfield")
        res["timings_s"]["fig1"] = _r(time.perf_counter() - t0, 1)
        log(f"fig1: {res['timings_s']['fig1']:.1f} s")
    if "fig2" in wanted:
        t0 = time.perf_counter()
        res["fig2"] = fig2(root / "fig2", engine)
        res["timings_s"]["fig2"] = _r(time.perf_counter() - t0, 1)
        log(f"fig2: {res['timings_s']['fig2']:.1f} s")
    if "conventions" in wanted:
        t0 = time.perf_counter()
        res["conventions"] = _convention_sweep(root, quick)
        res["timings_s"]["conventions"] = _r(time.perf_counter() - t0, 1)
        log(f"convention sweep: {res['timings_s']['conventions']:.1f} s")
        t0 = time.perf_counter()
        res["table4_structure"] = _structure_scan(root)
        res["timings_s"]["table4_structure"] = _r(time.perf_counter() - t0, 1)
        log(f"Table 4 structure scan: {res['timings_s']['table4_structure']:.1f} s")
    res["checks"] = _checks(res)
    res["timings_s"]["total"] = _r(time.perf_counter() - t_all, 1)
    (root / "reproduction.json").write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    log(f"total: {res['timings_s']['total']:.1f} s -> {root / 'reproduction.json'}")
    return res


def quick_numbers(doc: dict[str, Any]) -> dict[str, Any]:
    """The numbers REPRODUCTION.md quotes for a run, as they are printed there.

    ``tests/test_reproduce.py`` compares this, computed from a fresh
    ``rths reproduce --quick``, with the block in REPRODUCTION.md.
    """
    out: dict[str, Any] = {}
    if "fig1" in doc:
        b = doc["fig1"]["best"]
        out["fig1_best"] = [
            b["motion"],
            b["fema_normalized"],
            b["max_difference_mm"],
            b["max_error_pct"],
        ]
    if "fig2" in doc:
        out["fig2_ductility"] = {k: v["ductility"] for k, v in doc["fig2"]["panels"].items()}
    if "figs3_4" in doc:
        out["figs3_4_median_ms"] = {
            k: v["median_ms"] for k, v in doc["figs3_4"]["by_frequency"].items()
        }
    if "fig6" in doc:
        c = doc["fig6"]["curves"]["b"]
        i2 = c["delays_ms"].index(2.0)
        out["fig6_max_error_pct_at_2ms"] = {f: e[i2] for f, e in c["max_error_pct"].items()}
    if "figs7_10" in doc:
        out["figs7_10_median_ms"] = {
            k: v["median_ms"] for k, v in doc["figs7_10"]["by_preset"].items()
        }
    if "fig11" in doc:
        out["fig11_median_ms"] = {
            k: v["median_ms"] for k, v in doc["fig11"]["by_frequency"].items()
        }
    if "fig12" in doc and "regression" in doc["fig12"]:
        out["fig12_regression"] = doc["fig12"]["regression"]["coefficients"]
    if "table4" in doc:
        t = doc["table4"]
        out["table4_ductility"] = {k: v["ductility"] for k, v in t["cells"].items()}
        out["table4_max_error_pct"] = {k: v["max_error_pct"] for k, v in t["cells"].items()}
        out["table4_p_exceedance_pct"] = {k: v["p_exceedance_pct"] for k, v in t["cells"].items()}
        out["table4_within"] = t["within"]
    if "table4_structure" in doc:
        out["table4_structure"] = {
            _structure_label(r): {
                "stability_limit_delay_ms": r["stability_limit_delay_ms"],
                "ductility": r["ductility"],
                "eta_end": r["eta_end"],
                "max_error_range_pct": [r["max_error_min_pct"], r["max_error_max_pct"]],
                "doubling_exponent": r["doubling_exponent"],
                "cells_within": [r["ductility_within"], r["max_error_within"]],
            }
            for r in doc["table4_structure"]
        }
    return out
