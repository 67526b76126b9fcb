"""``rths motions``: list and inspect ground motions; shared ``--motion`` options.

Other command modules give their parsers the ground-motion options with
:func:`add_motion_arguments` and turn the parsed options into motions with
:func:`motions_from_args`, so that every ``--motion`` of rths accepts the same
IDs, files and suites, units and scaling options.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from ..errors import RthsInputError
from ..motions import (
    SETS,
    UNITS,
    G,
    Motion,
    fema_normalized,
    list_motions,
    load_motion,
    resolve_suite,
    scale_to_pga,
    scale_to_sa,
)
from ..motions.spectra import response_spectrum
from ..stats.fitsdocument import jsonable
from ..units import parse_time
from ._options import add_alias

# Periods [s] of the spectral ordinates printed by ``show``.
_SHOW_PERIODS = (0.2, 0.5, 1.0, 2.0)


# --------------------------------------------------------------------------
# Shared --motion options
# --------------------------------------------------------------------------
def add_motion_arguments(
    parser: argparse.ArgumentParser,
    suite: bool = False,
    *,
    default: str | None = None,
) -> None:
    """Add the ground-motion options to a parser.

    Adds ``--motion`` (built-in ID, file, or with ``suite=True`` a suite),
    ``--motion-dt``, ``--motion-units``, and the scaling options ``--scale``,
    ``--scale-to-pga``, ``--scale-to-sa`` with ``--sa-period``, and
    ``--fema-normalise``. Read them back with :func:`motions_from_args`.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The (sub)command parser.
    suite : bool
        If True, ``--motion`` may name several motions (default ``farfield``
        unless ``default`` says otherwise); if False, exactly one, and the
        option is required unless ``default`` is given.
    default : str, optional
        Default for ``--motion``.
    """
    if suite and default is None:
        default = "farfield"
    group = parser.add_argument_group("ground motion")
    what = (
        "suite: farfield (44), nearfield (56), IDs such as farfield/2/a, "
        "records such as farfield/2, files, directories, globs (farfield/1*/a, "
        "records/*.AT2), comma-separated"
        if suite
        else "one motion: a built-in ID such as farfield/2/a, or an .AT2 or text file"
    )
    group.add_argument(
        "--motion",
        metavar="SUITE" if suite else "ID|FILE",
        default=default,
        required=default is None,
        help=what + (f" (default: {default})" if default else ""),
    )
    group.add_argument(
        "--motion-dt",
        metavar="TIME",
        default=None,
        help="time step of one-column text files (0.01, 10ms)",
    )
    group.add_argument(
        "--motion-units",
        choices=list(UNITS),
        default="g",
        help="acceleration units of text files (default: g; AT2 files are in g)",
    )
    scaling = group.add_mutually_exclusive_group()
    scaling.add_argument(
        "--scale", metavar="FACTOR", type=float, help="multiply the acceleration by FACTOR"
    )
    scaling.add_argument(
        "--scale-to-pga",
        metavar="G",
        type=float,
        help="scale each motion to this peak ground acceleration [g]",
    )
    scaling.add_argument(
        "--scale-to-sa",
        metavar="G",
        type=float,
        help="scale each motion to this 5%%-damped Sa(--sa-period) [g]",
    )
    group.add_argument(
        "--sa-period",
        metavar="TIME",
        help="period of --scale-to-sa (1, 1s, 500ms)",
    )
    group.add_argument(
        "--fema-normalise",
        action="store_true",
        help="apply the FEMA P695 normalisation factors of the built-in records (before --scale)",
    )
    add_alias(group, "--fema-normalize", "--fema-normalise", dest="fema_normalise", flag=True)
    parser.set_defaults(_motion_suite=suite)


def motions_from_args(args: argparse.Namespace) -> list[Motion]:
    """Load and scale the motions named by the options of :func:`add_motion_arguments`.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options.

    Returns
    -------
    list of Motion
        In suite order (see :func:`rths.motions.resolve_suite`); one element
        when the parser was built with ``suite=False``. FEMA normalisation is
        applied first, then the scaling option.

    Raises
    ------
    RthsInputError
        Unknown motions or files, unreadable files, inconsistent options.
    """
    spec = getattr(args, "motion", None)
    if spec is None or not str(spec).strip():
        raise RthsInputError("--motion: no motion given")
    sa_period = _optional_time(args, "sa_period", "--sa-period")
    scale = getattr(args, "scale", None)
    pga = getattr(args, "scale_to_pga", None)
    sa = getattr(args, "scale_to_sa", None)
    normalize = bool(getattr(args, "fema_normalise", False))
    if sa is not None and sa_period is None:
        raise RthsInputError("--scale-to-sa needs --sa-period")
    if sa_period is not None and sa is None:
        raise RthsInputError("--sa-period only goes with --scale-to-sa")
    if normalize and (pga is not None or sa is not None):
        raise RthsInputError(
            "--fema-normalise with --scale-to-pga/--scale-to-sa: the per-motion "
            "scaling would undo the normalisation; use --fema-normalise --scale FACTOR"
        )
    for name, value in (("--scale", scale), ("--scale-to-pga", pga), ("--scale-to-sa", sa)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise RthsInputError(f"{name} must be > 0, got {value!r}")
    if sa_period is not None and not (math.isfinite(sa_period) and sa_period > 0):
        raise RthsInputError(f"--sa-period must be > 0, got {sa_period!r}")

    dt = _optional_time(args, "motion_dt", "--motion-dt")
    names = resolve_suite(spec)
    if not getattr(args, "_motion_suite", True) and len(names) != 1:
        raise RthsInputError(f"--motion takes one motion here, but {spec!r} names {len(names)}")
    units = getattr(args, "motion_units", "g") or "g"
    out = []
    for name in names:
        m = load_motion(name, dt=dt, units=units)
        option = "--fema-normalise"
        try:
            if normalize:
                m = fema_normalized(m)
            if scale is not None:
                option = f"--scale {scale:g}"
                m = m.scaled(scale)
            elif pga is not None:
                option = f"--scale-to-pga {pga:g}"
                m = scale_to_pga(m, pga)
            elif sa is not None:
                option = f"--scale-to-sa {sa:g}"
                m = scale_to_sa(m, sa, sa_period)
        except RthsInputError as exc:  # e.g. beyond 100 g: name the option too
            raise RthsInputError(f"{option}: {exc}") from None
        out.append(m)
    return out


def _optional_time(args: argparse.Namespace, attr: str, option: str) -> float | None:
    """A time option (``0.01``, ``10ms``) in seconds, or None when it was not given."""
    value = getattr(args, attr, None)
    return None if value is None else parse_time(value, option)


# --------------------------------------------------------------------------
# rths motions list / show
# --------------------------------------------------------------------------
def register(subparsers: Any) -> None:
    """Add the ``motions`` command and its ``list`` and ``show`` actions."""
    p = subparsers.add_parser(
        "motions",
        help="list and inspect ground motions (FEMA P695 sets, AT2 and text files)",
        description="List the built-in FEMA P695 ground motions, or show one motion.",
    )
    p.set_defaults(func=lambda args: _no_action(p))
    sub = p.add_subparsers(dest="motions_command", metavar="ACTION")

    pl = sub.add_parser("list", help="list a built-in record set")
    pl.add_argument("--set", choices=SETS, default="farfield", help="record set")
    pl.add_argument("--json", action="store_true", help="print JSON instead of a table")
    pl.set_defaults(func=_cmd_list)

    ps = sub.add_parser("show", help="metadata (and a plot) of one motion")
    ps.add_argument("motion", metavar="ID|FILE", help="built-in ID (farfield/2/a) or file")
    ps.add_argument(
        "--motion-dt", metavar="TIME", help="time step of a one-column file (0.01, 10ms)"
    )
    ps.add_argument("--motion-units", choices=list(UNITS), default="g", help="units of a text file")
    ps.add_argument("--json", action="store_true", help="print the metadata as JSON")
    ps.add_argument(
        "--plot",
        metavar="FILE.png",
        help="write the acceleration trace and the 5%%-damped spectrum to this image",
    )
    ps.set_defaults(func=_cmd_show)


def _no_action(parser: argparse.ArgumentParser) -> int:
    parser.print_help(sys.stderr)
    return 2


def _cmd_list(args: argparse.Namespace) -> int:
    rows = list_motions(args.set)
    if args.json:
        print(json.dumps(jsonable(rows), indent=1))
        return 0
    header = (
        "ID",
        "RSN",
        "Event",
        "Year",
        "M",
        "Station",
        "Comp",
        "PGA[g]",
        "dt[s]",
        "NPTS",
        "FEMA",
    )
    table = [
        (
            r["id"],
            str(r["rsn"]),
            r["event"],
            str(r["year"]),
            f"{r['magnitude']:.1f}",
            r["station"],
            r["component"],
            f"{r['pga_g']:.3f}",
            f"{r['dt']:g}",
            str(r["npts"]),
            f"{r['fema_factor']:.2f}",
        )
        for r in rows
    ]
    widths = [max(len(h), *(len(row[i]) for row in table)) for i, h in enumerate(header)]
    numeric = {1, 3, 4, 7, 8, 9, 10}

    def fmt(cells: tuple[str, ...]) -> str:
        return "  ".join(
            c.rjust(w) if i in numeric else c.ljust(w)
            for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        ).rstrip()

    print(fmt(header))
    print("  ".join("-" * w for w in widths))
    for row in table:
        print(fmt(row))
    print(f"{len(rows)} components; PGA is each component's own peak.")
    return 0


def _cmd_show(args: argparse.Namespace) -> int:
    dt = _optional_time(args, "motion_dt", "--motion-dt")
    names = resolve_suite(args.motion)
    if len(names) != 1:
        raise RthsInputError(
            f"show takes one motion, but {args.motion!r} names {len(names)}; "
            "use 'rths motions list'"
        )
    m = load_motion(names[0], dt=dt, units=args.motion_units)
    sa = response_spectrum(m.acceleration, m.dt, list(_SHOW_PERIODS))
    info = dict(m.metadata)
    info.update(
        id=m.id,
        dt=m.dt,
        npts=m.npts,
        duration=m.duration,
        pga_g=m.pga / G,
        sa_5pct_g={f"{t:g}": float(s) for t, s in zip(_SHOW_PERIODS, sa, strict=True)},
    )
    if args.plot:
        _plot(m, args.plot)
        info["plot"] = args.plot
    if args.json:
        print(json.dumps(jsonable(info), indent=1))
        return 0
    width = max(len(k) for k in info)
    for key, value in info.items():
        if key == "sa_5pct_g":
            value = ", ".join(f"Sa({t} s)={s:.3f}" for t, s in value.items())
        print(f"{key.ljust(width)}  {value}")
    return 0


def _plot(m: Motion, path: str) -> None:
    # Figure + the Agg canvas directly: no pyplot, so no global backend state
    # is touched in the calling process.
    # lazy: matplotlib (~0.4 s) only for --plot
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    periods = np.geomspace(0.02, 5.0, 120)
    sa = response_spectrum(m.acceleration, m.dt, periods)
    fig = Figure(figsize=(8.0, 6.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(2, 1)
    ax1.plot(m.time, m.acceleration / G, lw=0.6, color="k")
    ax1.set_xlabel("Time [s]")
    ax1.set_ylabel("Ground acceleration [g]")
    ax1.set_title(_title(m))
    ax1.grid(True, alpha=0.3)
    ax2.plot(periods, sa, color="C0")
    ax2.set_xscale("log")
    ax2.set_xlabel("Period T [s]")
    ax2.set_ylabel("Sa(T, 5 %) [g]")
    ax2.grid(True, which="both", alpha=0.3)
    try:
        fig.savefig(path, dpi=120)
    except (OSError, ValueError) as exc:
        raise RthsInputError(f"--plot {path}: cannot write the image ({exc})") from None


def _title(m: Motion) -> str:
    meta = m.metadata
    parts = [m.id]
    desc = ", ".join(str(meta[k]) for k in ("event", "station", "component") if meta.get(k))
    if desc:
        parts.append(desc)
    if meta.get("scale", 1.0) != 1.0:
        parts.append(f"x{meta['scale']:.3g}")
    return " - ".join(parts)
