"""``rths fit``: lognormal laws of critical delays from a study's results.

Reads ``DIR/results.parquet``, fits the pooled group and every group of the
``--by`` columns (and ductility bins), with cluster-bootstrap intervals and
goodness of fit, plus the ductility regression, and writes the fits JSON
(format in :func:`rths.stats.fit_results`).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

# rths.stats loads its modules on first use: pandas only when a fit runs, not at `rths` start-up
from .. import stats
from ..errors import RthsInputError, check_writable, require_seed, writing
from ..stats.fitsdocument import FitsDocument, describe_group
from ..units import parse_float_list
from ._options import add_alias

#: Default of ``--max-resamples``: more bootstrap resamples than this are refused
#: unless asked for, since their time and memory (8 bytes per resample and
#: statistic, every group) grow without bound while the intervals stop changing.
MAX_RESAMPLES = 100_000


def add_resamples_arguments(parser: argparse.ArgumentParser, help_prefix: str = "") -> None:
    """``--resamples`` and ``--max-resamples`` (``rths fit`` and ``rths report``)."""
    parser.add_argument(
        "--resamples",
        type=int,
        default=DEFAULT_RESAMPLES,
        help=f"{help_prefix}bootstrap resamples (default {DEFAULT_RESAMPLES})",
    )
    parser.add_argument(
        "--max-resamples",
        type=int,
        default=MAX_RESAMPLES,
        metavar="N",
        help=f"refuse more than N --resamples (default {MAX_RESAMPLES}); raise it to go ahead",
    )


#: Fewest bootstrap resamples (``--resamples``; so also the least ``--max-resamples``).
MIN_RESAMPLES = 100

#: ``--resamples``'s default, the unit of a refusal's cost.
DEFAULT_RESAMPLES = 2000


def check_bootstrap_options(args: argparse.Namespace) -> None:
    """``--seed`` >= 0; ``--resamples`` and ``--max-resamples`` >= 100, the first at
    most the second unless raised (``rths fit`` and ``rths report``)."""
    require_seed("--seed", args.seed)
    for option in ("--resamples", "--max-resamples"):
        value = getattr(args, option[2:].replace("-", "_"))
        if value < MIN_RESAMPLES:
            raise RthsInputError(f"{option} must be >= {MIN_RESAMPLES}, got {value}")
    if args.resamples > args.max_resamples:
        # the cost is time: every resample refits every group (memory is 8 bytes a
        # resample and statistic, kilobytes to megabytes)
        ratio = args.resamples / DEFAULT_RESAMPLES
        cost = f", {ratio:.3g} times the default's time" if ratio > 1 else ""
        raise RthsInputError(
            f"--resamples {args.resamples:,} is more than --max-resamples "
            f"{args.max_resamples:,} (every resample refits every group{cost}; intervals "
            f"settle by a few thousand); pass --max-resamples {args.resamples} to go ahead"
        )


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``fit`` subcommand."""
    p = subparsers.add_parser(
        "fit",
        help="fit lognormal laws of critical delays (results.parquet -> fits.json)",
        description=(
            "Fit lognormal laws of critical delays by maximum likelihood (censored "
            "MLE for runs whose error never reached the target), with cluster-"
            "bootstrap confidence intervals over ground-motion records, goodness "
            "of fit, and a regression of ln(critical delay) on ln(ductility)."
        ),
    )
    p.add_argument("dir", metavar="DIR", help="study directory with results.parquet (or the file)")
    p.add_argument(
        "--by",
        default="",
        metavar="COL,COL",
        help="group by these results columns (e.g. preset,natural_frequency); "
        "the pooled group of all rows is always fitted too",
    )
    p.add_argument(
        "--ductility-bins",
        metavar="E0,E1,...",
        help="also group by ductility demand in bins with these edges (e.g. 1,2,4,8)",
    )
    # --fit names the fits file in every command (read by assess and report); --out
    # is a directory everywhere, so the file this command writes is --fit here too
    p.add_argument("--fit", metavar="FITS.json", help="fits file to write (default DIR/fits.json)")
    add_alias(p, "--out", "--fit FITS.json", dest="fit", metavar="FITS.json")
    p.add_argument(
        "--target",
        type=float,
        metavar="PCT",
        help="MAX-error target in %% (required if the results hold several)",
    )
    p.add_argument("--confidence", type=float, default=0.95, help="confidence level (default 0.95)")
    add_resamples_arguments(p)
    p.add_argument(
        "--ci-method",
        choices=("BCa", "percentile"),
        default="BCa",
        help="bootstrap interval (default BCa)",
    )
    p.add_argument(
        "--gof", choices=("ad", "ks", "cvm"), default="ad", help="goodness-of-fit test (default ad)"
    )
    p.add_argument(
        "--regression",
        choices=("ductility", "ductility+frequency", "none"),
        default="ductility",
        help="ductility regression to fit (default ductility; skipped if no ductility data)",
    )
    p.add_argument(
        "--sigma-model",
        choices=("constant", "abs-residual"),
        default="constant",
        help="sigma of the ductility regression: constant residual sigma (default) "
        "or a regression of |residual| on ln(ductility)",
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--no-replicates",
        action="store_true",
        help="do not store bootstrap replicates (smaller file; assessment bounds then "
        "come from the CI box)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``rths fit``."""
    if not 0 < args.confidence < 1:
        raise RthsInputError(f"--confidence must be in (0, 1), got {args.confidence}")
    check_bootstrap_options(args)
    if args.target is not None and not (math.isfinite(args.target) and args.target > 0):
        raise RthsInputError(f"--target must be > 0, got {args.target}")
    src = Path(args.dir)
    rows, excluded = stats.load_results(src)
    out_option = "--fit" if args.fit else "the default of --fit"
    out = Path(args.fit) if args.fit else (src if src.is_dir() else src.parent) / "fits.json"
    check_writable(out, out_option)  # before the fit, which may take minutes
    by = [b.strip() for b in args.by.split(",") if b.strip()]
    bins = (
        parse_float_list(args.ductility_bins, "--ductility-bins") if args.ductility_bins else None
    )
    results_file = src / "results.parquet" if src.is_dir() else src
    doc = stats.fit_results(
        rows,
        by=by,
        ductility_bins=bins,
        target_pct=args.target,
        confidence_level=args.confidence,
        n_resamples=args.resamples,
        method=args.ci_method,
        gof_statistic=args.gof,
        regression=None if args.regression == "none" else args.regression,
        sigma_model=args.sigma_model,
        seed=args.seed,
        replicates=not args.no_replicates,
        source=str(results_file.resolve()),
        excluded=excluded,
        progress=not args.no_progress,
    )
    with writing(out, out_option):
        doc.write(out)
    _print_summary(doc, out)
    _warn_poor_fits(doc)
    return 0


def _warn_poor_fits(doc: FitsDocument) -> None:
    """One stderr line per group whose goodness-of-fit p-value is below the test's level."""
    for g in doc.groups:
        if stats.poor_fit(g.gof):
            test = str(g.gof.get("test", "")).split(" on ")[0] or "goodness of fit"
            print(
                f"warning: {g.label}: poor lognormal fit ({test} p-value "
                f"{g.gof['pvalue']:.3g} < {stats.GOF_LEVEL:g})",
                file=sys.stderr,
            )


def _print_summary(doc: FitsDocument, out: Path) -> None:
    ex = doc.excluded
    n_ex = sum(ex.values())
    print(
        f"target {doc.target_pct:g} %: {len(doc.groups)} group(s) fitted"
        + (
            f"; excluded {n_ex} row(s) (" + ", ".join(f"{k} {v}" for k, v in ex.items() if v) + ")"
            if n_ex
            else ""
        )
    )
    conf = doc.bootstrap["confidence_level"]
    head = f"{'group':<36} {'n':>4} {'cens':>4} {'mu':>8} {'sigma':>6} {'median':>10}"
    head += f"  {f'{conf:.0%} CI median':>22}  {'GoF p':>6}"
    print(head)
    for g in doc.groups:
        ci = g.ci
        ci_txt = (
            f"[{ci['median_s'][0] * 1e3:.3g}, {ci['median_s'][1] * 1e3:.3g}] ms"
            if ci and ci["median_s"][0] is not None
            else "-"
        )
        p_txt = f"{g.gof['pvalue']:.3f}" if g.gof else "-"
        print(
            f"{g.label:<36} {g.n:>4} {g.n_censored:>4} "
            f"{g.mu:>8.4f} {g.sigma:>6.3f} {g.median_s * 1e3:>7.3g} ms"
            f"  {ci_txt:>22}  {p_txt:>6}"
        )
    for s in doc.skipped:
        print(f"skipped {describe_group(s['group'])}: {s['reason']}")
    reg = doc.ductility_regression
    if reg is not None:
        terms = " ".join(f"{v:+.4f} {k}" for k, v in reg.coefficients.items() if k != "intercept")
        print(
            f"ductility regression: ln tau = {reg.coefficients['intercept']:.4f} {terms}, "
            f"sigma {reg.sigma:.3f} ({reg.sigma_model}), n {reg.n}"
        )
    for note in doc.notes or []:
        print(f"note: {note}")
    print(f"wrote {out}")
