"""Benchmark of a whole study: the critical-delay distribution over 44 far-field components.

One configuration (f = 1 Hz, zeta = 0.02, specimen ``none``, u_y = elastic
peak / 4, pure delay without compensation, CR, dt = 1/1024 s, 10 % target,
search bound 50 ms) over the 44 FEMA P695 far-field components, run through
:func:`rths.batch.orchestration.run_study` exactly as ``rths study`` runs it, into a
fresh directory each time (so nothing is resumed). Wall time includes starting
the worker processes, the warm-up and writing the task files.

Prints, for the native engine, the seconds and throughput with 1 and 2 workers
(goal: <= 10 s on a 2-core machine) and the fitted lognormal law; then the FMU
engine through lane pools (``--lanes``, default 64) with 1 and 2 worker
processes (one lane pool each; :mod:`rths.batch.lanepool`), its seconds, the ratio
to the native engine with the most workers, and whether the rows are
identical to the native engine's. Asserts nothing.

    python benchmarks/bench_study.py
    python benchmarks/bench_study.py --workers 1,2 --fmu-workers 1,2 --lanes 64
    python benchmarks/bench_study.py --no-fmu
    python benchmarks/bench_study.py --motions 8 --actuator servo-hydraulic --target 30
    python benchmarks/bench_study.py --motions 8 --actuator servo-hydraulic \\
        --target 30 --actuator-fmu servohydraulic --fmu-workers 1

``--motions N`` takes the first N components only (a short run), ``--target``
the MAX error target [%] (the plant's own lag exceeds 10 % at 1 Hz); ``--actuator``
the actuator model of both engines; ``--actuator-fmu FILE`` (``servohydraulic``:
rths's C ServoHydraulic.fmu, ``rths fmus build``) a user FMU as the FMU engine's
actuator, one system per FMU (:class:`rths.fmi.master.CosimSystem`'s compiled
loop), against the native engine with ``--actuator``.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from rths import stats
from rths.batch.lanepool import lane_plan
from rths.batch.orchestration import run_study
from rths.batch.study import parse_study

STUDY = """
name = "bench-farfield-1hz"
motions = ["farfield"]
frequencies = [1.0]
presets = ["none"]
strength_ratios = [4.0]
damping = [0.02]
targets = [10.0]
max_delay = "50ms"

[[actuators]]
model = "pure-delay"
compensation = "none"
"""


def _study_text(
    frequencies: str,
    motions: int = 0,
    actuator: str = "pure-delay",
    fmu: str | None = None,
    target: float = 10.0,
) -> str:
    """The study with these natural frequencies [Hz] (``"1.0,2.0"``: 2 x 44 tasks), the
    first ``motions`` far-field components (0: all 44), the actuator ``model``, with
    ``fmu`` that FMU file as the actuator (``[fmus.actuator]``), and ``target`` [%]."""
    text = STUDY.replace("frequencies = [1.0]", f"frequencies = [{frequencies}]")
    text = text.replace("targets = [10.0]", f"targets = [{target}]")
    if motions:
        names = [f"farfield/{k // 2 + 1}/{'ab'[k % 2]}" for k in range(motions)]
        text = text.replace('motions = ["farfield"]', f"motions = {names!r}".replace("'", '"'))
    text = text.replace('model = "pure-delay"', f'model = "{actuator}"')
    if fmu is not None:
        text += f'\n[fmus.actuator]\nfile = "{fmu}"\n'
    return text


def _run(
    engine: str, workers: int, root: Path, lanes: int | None = None, text: str = STUDY
) -> tuple[float, pd.DataFrame]:
    study = parse_study(text, root / "bench.toml")
    out = root / f"{engine}-{workers}-{lanes}"
    t0 = time.perf_counter()
    report = run_study(study, out, engine=engine, workers=workers, progress=False, lanes=lanes)
    seconds = time.perf_counter() - t0
    if report.errors:
        print(f"  warning: {report.errors} task(s) failed")
    return seconds, pd.read_parquet(out / "results.parquet")


def _describe(df: pd.DataFrame) -> str:
    ok = df[df["status"] == "ok"]
    if ok.empty:
        return f"no task ok: {df['error'].iloc[0]}"
    tau = ok["critical_delay_s"].to_numpy()
    cens = ok["censored"].to_numpy(dtype=bool)
    try:
        mu, sigma = stats.fit_lognormal(tau, cens)
        law = f"median {math.exp(mu) * 1e3:.2f} ms, sigma_ln {sigma:.3f}"
    except Exception as exc:  # noqa: BLE001 - a benchmark reports, it does not stop
        law = f"no fit ({exc})"
    return (
        f"{len(ok)} ok, {int(cens.sum())} censored; tau_c {tau.min() * 1e3:.2f}-"
        f"{tau.max() * 1e3:.2f} ms; {law}; {ok['n_runs'].mean():.1f} runs/task"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", default="1,2", help="native worker counts (default 1,2)")
    parser.add_argument(
        "--fmu-workers", default="1,2", help="FMU engine worker processes (default 1,2)"
    )
    parser.add_argument("--lanes", type=int, default=64, help="FMU engine lanes (default 64)")
    parser.add_argument(
        "--frequencies",
        default="1.0",
        help="natural frequencies [Hz], one configuration each (default 1.0: 44 tasks)",
    )
    parser.add_argument("--no-fmu", action="store_true", help="skip the FMU engine")
    parser.add_argument(
        "--motions", type=int, default=0, help="the first N far-field components (default all 44)"
    )
    parser.add_argument(
        "--actuator", default="pure-delay", help="actuator model (e.g. servo-hydraulic)"
    )
    parser.add_argument(
        "--actuator-fmu",
        default=None,
        help="a user FMU as the FMU engine's actuator ('servohydraulic': rths's C "
        "ServoHydraulic.fmu); the native engine runs --actuator",
    )
    parser.add_argument("--target", type=float, default=10.0, help="target [%%] (default 10)")
    args = parser.parse_args()
    counts = [int(w) for w in args.workers.split(",") if w.strip()]

    text = _study_text(args.frequencies, args.motions, args.actuator, target=args.target)
    fmu_text = text
    if args.actuator_fmu is not None:
        fmu = args.actuator_fmu
        if fmu == "servohydraulic":
            from rths.fmi.build import servohydraulic_fmu

            fmu = str(servohydraulic_fmu())
        # the FMU is the actuator model; the study's delay is its `delay` parameter
        fmu_text = _study_text(args.frequencies, args.motions, "pure-delay", fmu, args.target)
    study = parse_study(text, "bench.toml")
    tasks = study.tasks()
    print(
        f"study: {len(tasks)} tasks ({len(study.motions)} far-field components x "
        f"{len(tasks) // len(study.motions)} configurations), {os.cpu_count()} CPUs"
    )
    with tempfile.TemporaryDirectory(prefix="rths-bench-") as tmp:
        root = Path(tmp)
        native: dict[int, tuple[float, pd.DataFrame]] = {}
        print("\nnative engine")
        # task-s: sum of the tasks' own wall times; the rest of "seconds" is
        # start-up (spawning and warming up workers) and the parent's writing.
        print(f"  {'workers':>7} {'seconds':>8} {'tasks/s':>8} {'speed-up':>8} {'task-s':>8}")
        for w in counts:
            native[w] = _run("native", w, root, text=text)
            s, df = native[w]
            base = native[counts[0]][0]
            busy = df.drop_duplicates("task_id")["elapsed_s"].sum()
            print(f"  {w:>7} {s:>8.2f} {len(tasks) / s:>8.2f} {base / s:>8.2f} {busy:>8.2f}")
        ref = native[counts[0]][1]
        print("  " + _describe(ref))
        for w, (_, df) in native.items():
            same = np.array_equal(ref["critical_delay_s"], df["critical_delay_s"])
            if w != counts[0]:
                print(f"  workers={w} identical to workers={counts[0]}: {same}")

        if args.no_fmu:
            return
        if importlib.util.find_spec("rths.fmi.engine") is None:
            print("\nFMU engine: rths.fmi.master not available, skipped")
            return
        w_native = max(native)
        s_native = native[w_native][0]
        volatile = ["elapsed_s", "engine"]
        print(f"\nFMU engine, lanes = {args.lanes} (a lane pool per worker process)")
        print(
            f"  {'workers':>7} {'pools':>9} {'seconds':>8} {'tasks/s':>8} {'/native':>8}"
            "  rows identical"
        )
        for w in [int(w) for w in args.fmu_workers.split(",") if w.strip()]:
            procs, per = lane_plan(args.lanes, len(tasks), w)
            s, df = _run("fmu", w, root, lanes=args.lanes, text=fmu_text)
            same = df.drop(columns=volatile).equals(ref.drop(columns=volatile))
            if not same and args.actuator_fmu is not None:
                # a user FMU's task ids and plant differ from the native run's: compare
                # the critical delays (the C plant equals the kernel to ~1e-9)
                a, b = ref["critical_delay_s"].to_numpy(), df["critical_delay_s"].to_numpy()
                same = f"tau_c max |diff| {np.max(np.abs(a - b)):.2e} s"
            pools = f"{procs} x {per}"
            print(
                f"  {w:>7} {pools:>9} {s:>8.2f} {len(tasks) / s:>8.2f} {s / s_native:>7.1f}x  {same}"
            )
        print("  (pools: processes x lanes, rths.batch.lanepool.lane_plan)")
        print(f"  (/native: over the native engine with {w_native} workers, {s_native:.2f} s)")
        print("  " + _describe(df))
    load = os.getloadavg()
    print(f"\nload average at end: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
