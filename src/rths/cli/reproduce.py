"""``rths reproduce``: every experiment of the seed paper, one command.

Runs the ``orchestration/studies/paper-*.toml`` studies (resumable), their
fits and reports, Fig. 1, Table 4 and the convention sweep, and writes
``DIR/reproduction.json`` (see :mod:`rths.paper.reproduce` and REPRODUCTION.md).
"""

from __future__ import annotations

import argparse
import sys

from ..errors import check_writable, writing
from ._options import add_engine_argument


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``reproduce`` subcommand."""
    p = subparsers.add_parser(
        "reproduce",
        help="reproduce the seed paper end to end (all studies, reports, Table 4)",
        description=(
            "Run every study of the seed paper (Figs. 1-12, Table 4), fit and report "
            "them, and write DIR/reproduction.json with the key numbers, DIR/table4.csv/.md "
            "and a convention sweep. Re-running into the same DIR resumes the studies. "
            "--quick runs a reduced version (far-field records 1-4, 8 components, instead of "
            "22 records x 2 = 44); README.md states how long each takes."
        ),
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="output directory (default runs/reproduce, or runs/reproduce-quick with --quick)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="reduced version: far-field records 1-4 (8 components), fewer cases",
    )
    add_engine_argument(
        p,
        "fmu",
        "the product's co-simulation, through lane FMUs, about 1.5-2x native's time; native "
        "gives the same numbers (REPRODUCTION.md) faster",
    )
    p.add_argument(
        "--workers", type=int, default=None, metavar="N", help="worker processes per study"
    )
    p.add_argument(
        "--lanes",
        type=int,
        default=None,
        metavar="L",
        help="with --engine fmu: systems per lane FMU call, the studies' runs kept in a lane "
        "pool per worker process (up to --workers, when a study's tasks fill more than one "
        "pool) (default 64; 1: the single-system FMUs, "
        "task by task)",
    )
    p.add_argument(
        "--studies",
        metavar="DIR",
        default=None,
        help="directory of the paper-*.toml study files (default: the source tree's)",
    )
    p.add_argument(
        "--only",
        metavar="KEY,KEY",
        default=None,
        help="run only these steps: fig1, fig2, figs3_4, fig6, figs7_10, fig11, fig12, table4, "
        "conventions (table4 implies fig12)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..paper.reproduce import reproduce  # lazy: pandas, scipy, matplotlib, pyarrow

    out = args.out or ("runs/reproduce-quick" if args.quick else "runs/reproduce")
    only = [s.strip() for s in args.only.split(",") if s.strip()] if args.only else None
    option = "--out" if args.out else "the default of --out"
    check_writable(out, option, directory=True)  # before hours of studies
    with writing(out, option):
        reproduce(
            out,
            quick=args.quick,
            engine=args.engine,
            workers=args.workers,
            lanes=args.lanes,
            studies=args.studies,
            only=only,
            progress=not args.no_progress,
            log=lambda line: print(line, flush=True, file=sys.stdout),
        )
    return 0
