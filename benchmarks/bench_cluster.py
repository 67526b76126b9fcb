"""Benchmark of a study on a Dask cluster: the FMU engine (lane pools in the workers) vs native.

Starts a ``distributed.LocalCluster`` (a scheduler and ``--workers`` worker
processes of one thread each, on loopback) and runs the study of
``benchmarks/bench_study.py`` (44 far-field components, or more with
``--frequencies``) through :func:`rths.batch.orchestration.run_study` with
``scheduler=`` the cluster, as ``rths study --scheduler`` does, into a fresh
directory each time: native, then the FMU engine twice (the first run on fresh
workers loads the lane FMUs and compiles their lane loops in each worker;
the second finds them in the workers), then native again. Prints the seconds
of each run, the FMU/native ratios (warm FMU over the faster native) and
whether the FMU rows equal the native rows. Asserts nothing.

    python benchmarks/bench_cluster.py
    python benchmarks/bench_cluster.py --workers 2 --frequencies 1.0,2.0 --lanes 64
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import pandas as pd
from bench_study import _study_text

from rths.batch.orchestration import run_study
from rths.batch.study import parse_study

# columns that differ between two engines' runs of the same tasks
_VOLATILE = ["elapsed_s", "engine"]


def _run(
    engine: str, scheduler: str, root: Path, text: str, lanes: int, tag: str
) -> tuple[float, pd.DataFrame]:
    study = parse_study(text, root / "bench.toml")
    out = root / f"{engine}-{tag}"
    t0 = time.perf_counter()
    lanes = lanes if engine == "fmu" else None
    report = run_study(study, out, engine=engine, scheduler=scheduler, progress=False, lanes=lanes)
    seconds = time.perf_counter() - t0
    if report.errors:
        print(f"  warning: {report.errors} task(s) failed")
    return seconds, pd.read_parquet(out / "results.parquet").drop(columns=_VOLATILE)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="Dask worker processes")
    ap.add_argument("--frequencies", default="1.0", help="natural frequencies [Hz], 44 tasks each")
    ap.add_argument("--lanes", type=int, default=64, help="lanes of the FMU engine")
    args = ap.parse_args()
    import distributed

    text = _study_text(args.frequencies)
    with (
        tempfile.TemporaryDirectory() as tmp,
        distributed.LocalCluster(
            n_workers=args.workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
    ):
        root = Path(tmp)
        address = cluster.scheduler_address
        runs = [("native", "1"), ("fmu", "cold"), ("fmu", "warm"), ("native", "2")]
        seconds: dict[tuple[str, str], float] = {}
        rows: dict[str, pd.DataFrame] = {}
        for engine, tag in runs:
            s, df = _run(engine, address, root, text, args.lanes, tag)
            seconds[engine, tag] = s
            rows[engine] = df
            print(f"{engine:6s} {tag:4s}  {s:7.2f} s  ({len(df)} rows, {args.workers} workers)")
    native = min(seconds["native", "1"], seconds["native", "2"])
    print(
        f"fmu/native: warm {seconds['fmu', 'warm'] / native:.2f}x, "
        f"cold {seconds['fmu', 'cold'] / native:.2f}x (native {native:.2f} s)"
    )
    same = rows["fmu"].reset_index(drop=True).equals(rows["native"].reset_index(drop=True))
    print(f"fmu rows identical to native: {same}")


if __name__ == "__main__":
    main()
