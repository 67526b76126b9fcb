"""The index of a reproduction: ``index.html`` and ``index.md`` at the top of ``--out``.

:func:`rths.paper.reproduce.reproduce` records every report, figure and table
it writes in ``reproduction.json``'s ``outputs`` list (:func:`record`, one
entry per file, with the step that wrote it). :func:`write_index` turns that
list, and nothing else, into one section per step: what it shows, the seed's
claim and the verdict of ``reproduction.json``'s ``checks`` where there is one,
and a link to each file. A file that was not written cannot be listed, and one
that was cannot be forgotten.
"""

from __future__ import annotations

import html
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["STEPS", "Step", "record", "write_index"]


@dataclass(frozen=True)
class Step:
    """How the index presents one step of the reproduction.

    Attributes
    ----------
    title : str
        Heading ("Figs. 3-4: critical delay, linear structure").
    shows : str
        One line: what its files show, and the seed's claim.
    checks : tuple of str
        Keys of ``reproduction.json``'s ``checks`` that judge that claim.
    """

    title: str
    shows: str
    checks: tuple[str, ...] = ()


#: The steps of :func:`rths.paper.reproduce.reproduce`, in reading order.
STEPS: dict[str, Step] = {
    "fig1": Step(
        "Fig. 1: one exact vs delayed run",
        "Linear 2 Hz, 2 % damping, 2 ms delay; every far-field component ranked against the "
        "seed's 45.5 mm / 54.1 % (fig1.json).",
    ),
    "fig2": Step(
        "Fig. 2: hysteresis of the generalized Bouc-Wen specimen",
        "Loops without degradation, with stiffness or strength degradation and with pinching "
        "(exact runs, strength ratio R = 8, m = 1 kg).",
        ("fig2_model_features",),
    ),
    "figs3_4": Step(
        "Figs. 3-4: critical delay of a linear structure",
        "Lognormal laws of the critical delay at 1 and 1.75 Hz. Seed: a good fit, and a stiffer "
        "structure tolerates less delay.",
        ("figs3_4_higher_frequency_smaller_median_and_spread",),
    ),
    "fig6": Step(
        "Fig. 6: MAX error against delay",
        "1-5 Hz, no degradation, Northridge Canyon Country. Seed: at a given delay the MAX error "
        "grows with the natural frequency.",
        ("fig6_max_error_grows_with_frequency",),
    ),
    "figs7_10": Step(
        "Figs. 7-10: stiffness and strength degradation",
        "Critical-delay laws per Table 2 preset at 1 Hz. Seed: stiffness degradation shifts them "
        "to smaller delays; strength degradation leaves them almost unchanged.",
        ("stiffness_degradation_shifts_to_smaller_delays", "strength_degradation_almost_unchanged"),
    ),
    "fig11": Step(
        "Fig. 11: natural frequency",
        "Critical-delay laws at 1-5 Hz, significant stiffness degradation. Seed: a higher "
        "frequency gives a smaller mean and spread.",
        ("fig11_higher_frequency_smaller_median_and_spread",),
    ),
    "fig12": Step(
        "Fig. 12: ductility demand",
        "Critical-delay laws by ductility bin and the regression on ln D. Seed: a larger ductility "
        "demand shifts the law to larger delays and widens it.",
        ("higher_ductility_larger_delays",),
    ),
    "table4": Step(
        "Table 4: Gazli-Karakyr at scales 1-4",
        "Ours beside the seed's 36 cells. The stated structure (4 Hz, 2 %) is unstable under "
        "every delay of the table; see table4_structure.md.",
        ("table4_ductility_rises_with_scale", "table4_needs_a_delay_margin"),
    ),
    "conventions": Step(
        "Table 4 under other conventions",
        "Energy normalisation, damping, actuator model, padding, record and degradation rate, "
        "each with u_y re-solved for the seed's ductility 1.111.",
    ),
    "table4_structure": Step(
        "Table 4 for other structures",
        "Other natural frequencies and damping ratios beside each one's delay stability limit "
        "tau*: which structure gives the seed's pattern.",
        ("table4_needs_a_delay_margin",),
    ),
    "reproduction": Step(
        "Key numbers",
        "Every figure's and table's numbers, the checks behind the verdicts here and the timings "
        "(REPRODUCTION.md quotes them).",
        ("lognormal_gof_pass_5pct",),
    ),
}


def record(outputs: list[dict[str, str]], step: str, root: Path, paths: Iterable[Any]) -> None:
    """Append the files ``paths`` written by ``step`` to ``outputs``.

    Parameters
    ----------
    outputs : list of dict
        ``reproduction.json``'s ``outputs``: ``{"step", "path"}`` with ``path``
        relative to ``root``, in POSIX form (a link in both index files).
    step : str
        A key of :data:`STEPS`.
    root : Path
        The reproduction's ``--out``.
    paths : iterable of str or Path
        The files written: under ``root`` (as ``root`` is spelled) or relative to it;
        a file already in ``outputs`` is not added again.
    """
    if step not in STEPS:
        raise KeyError(f"no index entry for step {step!r}")  # a new step needs its line
    seen = {o["path"] for o in outputs}
    for p in map(Path, paths):
        try:  # a path under root, as root was given (absolute or not)
            rel = p.relative_to(root).as_posix()
        except ValueError:  # already relative to root
            rel = p.as_posix()
        if rel not in seen:  # Fig. 1's best match may be the record it also draws
            seen.add(rel)
            outputs.append({"step": step, "path": rel})


def _words(key: str) -> str:
    return key.replace("_", " ").replace(" pct", " %")


def _verdict(step: Step, res: dict[str, Any]) -> list[str]:
    """The verdicts of ``step``'s checks: each yes/no of ``reproduction.json``'s ``checks``."""
    checks = res.get("checks", {})
    lines = []
    for key in step.checks:
        chk = checks.get(key)
        if isinstance(chk, bool):
            lines.append(f"{_words(key)}: {'yes' if chk else 'no'}")
        elif key == "lognormal_gof_pass_5pct" and isinstance(chk, dict):
            lines.append(
                f"lognormal fits passing the goodness-of-fit test at 5 %: "
                f"{chk['passing']} of {chk['groups']}"
            )
        elif isinstance(chk, dict):  # the step's title names what is checked
            lines += [
                f"{_words(k)}: {'yes' if v else 'no'}"
                for k, v in chk.items()
                if isinstance(v, bool)
            ]
    t4 = res.get("table4")
    if step is STEPS["table4"] and isinstance(t4, dict) and "within" in t4:
        w, c = t4["within"], t4["compared"]
        lines.insert(
            0,
            f"{sum(w.values())} of {sum(c.values())} cells within tolerance (ductility "
            f"{w['ductility']}, MAX error {w['max_error_pct']}, probability {w['p_exceedance_pct']})",
        )
    return lines


def _sections(res: dict[str, Any]) -> list[tuple[Step, list[str], list[str]]]:
    """(step, verdict lines, file paths) per step that wrote something, in :data:`STEPS` order."""
    files: dict[str, list[str]] = {}
    for o in res.get("outputs", []):
        files.setdefault(o["step"], []).append(o["path"])
    return [(STEPS[k], _verdict(STEPS[k], res), files[k]) for k in STEPS if k in files]


def _header(res: dict[str, Any]) -> str:
    return (
        f"rths {res.get('rths_version', '')} reproduction of Ryan, Chen & Richardson (ICASP12, "
        f"2015): {res.get('variant', '')} variant, {res.get('engine', '')} engine. Each section "
        "links what one step wrote; the verdicts are reproduction.json's checks, and "
        "REPRODUCTION.md compares every number with the paper."
    )


def _split(paths: list[str]) -> tuple[list[str], list[str]]:
    """(reports, tables and data; figures): figures go on one line, by file name."""
    return [p for p in paths if not p.endswith(".png")], [p for p in paths if p.endswith(".png")]


def _markdown(res: dict[str, Any]) -> str:
    out = ["# Reproduction: what to open", "", _header(res), ""]
    for step, verdict, paths in _sections(res):
        files, figures = _split(paths)
        out += [f"## {step.title}", "", step.shows, ""]
        out += [f"- verdict: {v}" for v in verdict]
        out += [f"- [{p}]({p})" for p in files]
        if figures:
            out.append("- figures: " + ", ".join(f"[{Path(p).name}]({p})" for p in figures))
        out.append("")
    return "\n".join(out)


def _html(res: dict[str, Any]) -> str:
    e = html.escape
    out = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8"><title>rths reproduction</title>',
        "<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4}"
        ".verdict{color:#444}</style></head><body>",
        "<h1>Reproduction: what to open</h1>",
        f"<p>{e(_header(res))}</p>",
    ]
    for step, verdict, paths in _sections(res):
        files, figures = _split(paths)
        out += [f"<h2>{e(step.title)}</h2>", f"<p>{e(step.shows)}</p>", "<ul>"]
        out += [f'<li class="verdict">verdict: {e(v)}</li>' for v in verdict]
        out += [f'<li><a href="{e(p, quote=True)}">{e(p)}</a></li>' for p in files]
        if figures:
            links = (f'<a href="{e(p, quote=True)}">{e(Path(p).name)}</a>' for p in figures)
            out.append("<li>figures: " + ", ".join(links) + "</li>")
        out.append("</ul>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"


def write_index(root: Path, res: dict[str, Any]) -> Path:
    """Write ``root/index.html`` and ``root/index.md`` from ``res["outputs"]``; return the HTML's path.

    Parameters
    ----------
    root : Path
        The reproduction's ``--out``.
    res : dict
        The ``reproduction.json`` document (``outputs``, ``checks``, ``table4``).
    """
    (root / "index.md").write_text(_markdown(res), encoding="utf-8")
    path = root / "index.html"
    path.write_text(_html(res), encoding="utf-8")
    return path
