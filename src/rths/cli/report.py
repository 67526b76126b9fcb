"""``rths report``: tables and figures of a study's critical-delay laws.

Reads ``DIR/results.parquet`` and ``DIR/fits.json`` (or ``--fit``; fitted on
the fly if there is none) and writes ``DIR/report/``: a self-contained
``report.html``, ``report.md`` with ``figures/*.png``, and every table as
``tables/*.csv`` and ``tables/*.tex`` (see :mod:`rths.report`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import check_writable, require_delay, writing
from ..units import parse_float_list, parse_time_range
from .fit import add_resamples_arguments, check_bootstrap_options


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``report`` subcommand."""
    p = subparsers.add_parser(
        "report",
        help="write a report (HTML, Markdown, LaTeX/CSV tables, figures) of a study",
        description=(
            "Write DIR/report/: lognormal fit tables, probability of exceedance at "
            "given delays, a per-scale table (ductility, probability, MAX error) when "
            "the results have several scales and probe columns, histograms with fitted "
            "pdfs, Q-Q plots, the failure-probability area and pdf comparisons across "
            "groups, as a self-contained report.html, report.md, and CSV/LaTeX tables."
        ),
    )
    p.add_argument("dir", metavar="DIR", help="study directory with results.parquet")
    p.add_argument(
        "--format",
        default="md,html,latex,csv",
        metavar="FMT,FMT",
        help="outputs: any of md, html, latex, csv (default all)",
    )
    p.add_argument(
        "--fit",
        metavar="FITS.json",
        help="fits file (default DIR/fits.json if present, else fit on the fly)",
    )
    p.add_argument(
        "--by",
        metavar="COL,COL",
        help="grouping columns; if the fits file is grouped otherwise, the report re-fits",
    )
    p.add_argument(
        "--ductility-bins",
        metavar="E0,E1,...",
        help="ductility bin edges for fits made by the report",
    )
    p.add_argument("--target", type=float, metavar="PCT", help="MAX-error target in %%")
    p.add_argument(
        "--delays",
        default="1ms,2ms,4ms,8ms",
        metavar="DELAY,DELAY",
        help="delays of the probability-of-exceedance table (default 1ms,2ms,4ms,8ms; "
        "plain numbers are s)",
    )
    add_resamples_arguments(p, help_prefix="for fits made by the report: ")
    p.add_argument("--seed", type=int, default=0, help="random seed of such fits (default 0)")
    p.set_defaults(func=run)


def _parse_delays(text: str) -> list[float]:
    # the one list reader (no empty item, no delay twice), each a delay > 0
    return [require_delay("--delays", d, positive=True) for d in parse_time_range(text, "--delays")]


def run(args: argparse.Namespace) -> int:
    """Run ``rths report``."""
    from .. import report  # lazy: pandas, matplotlib (~0.6 s)

    check_bootstrap_options(args)
    by = None
    if args.by is not None:
        by = [b.strip() for b in args.by.split(",") if b.strip()]
    bins = (
        parse_float_list(args.ductility_bins, "--ductility-bins") if args.ductility_bins else None
    )
    src = Path(args.dir)
    out_dir = (src if src.is_dir() else src.parent) / "report"
    if src.exists():
        # before the fits and figures: DIR/report/ must be writable
        check_writable(out_dir, "the report directory of DIR", directory=True)
    with writing(out_dir, "the report directory of DIR"):
        rep = report.build_report(
            args.dir,
            formats=args.format,
            fits_path=args.fit,
            by=by,
            ductility_bins=bins,
            target_pct=args.target,
            delays_s=_parse_delays(args.delays),
            n_resamples=args.resamples,
            seed=args.seed,
        )
    print(f"fits: {rep.fits_source}")
    for note in rep.notes:
        print(f"note: {note}")
    print(f"wrote {len(rep.files)} file(s) to {rep.out_dir}")
    for name in ("report.html", "report.md"):
        if (rep.out_dir / name).is_file():
            print(f"  {rep.out_dir / name}")
    return 0
