"""Benchmark of a study on a Dask cluster: the FMU engine (lane pools in the workers) vs native.

Starts a ``distributed.LocalCluster`` (a scheduler and ``--workers`` worker
processes of one thread each, on loopback) and runs the study of
``benchmarks/bench_study.py`` (44 far-field components, or more with
``--frequencies``) through :func:`rths.batch.orchestration.run_study` with
``scheduler=`` the cluster, as ``rths study --scheduler`` does, into a fresh
directory each time: native and the FMU engine on fresh workers (each worker
loads its lane pool and compiles its lane loops at its first batch), then
``--repeat`` warm runs of each, alternated. Prints the seconds of each run, the
FMU/native ratio of the best warm runs and of each pair, and whether the FMU
rows equal the native rows. Asserts nothing.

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
    ap.add_argument("--repeat", type=int, default=3, help="warm runs of each engine")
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
        # fresh workers first (each loads and compiles what its engine needs), then
        # the warm runs alternated, so that both engines see the same load
        runs = [("native", "cold"), ("fmu", "cold")]
        runs += [(e, f"warm{k}") for k in range(args.repeat) for e in ("fmu", "native")]
        seconds: dict[str, list[float]] = {"fmu": [], "native": []}
        rows: dict[str, pd.DataFrame] = {}
        for engine, tag in runs:
            s, df = _run(engine, address, root, text, args.lanes, tag)
            if tag != "cold":
                seconds[engine].append(s)
            rows[engine] = df
            print(f"{engine:6s} {tag:5s}  {s:7.2f} s  ({len(df)} rows, {args.workers} workers)")
    fmu, native = min(seconds["fmu"]), min(seconds["native"])
    ratios = sorted(f / n for f, n in zip(seconds["fmu"], seconds["native"], strict=True))
    print(
        f"fmu/native, warm: best {fmu:.2f} s / {native:.2f} s = {fmu / native:.2f}x; "
        f"run by run {', '.join(f'{r:.2f}x' for r in ratios)}"
    )
    same = rows["fmu"].reset_index(drop=True).equals(rows["native"].reset_index(drop=True))
    print(f"fmu rows identical to native: {same}")


if __name__ == "__main__":
    main()
