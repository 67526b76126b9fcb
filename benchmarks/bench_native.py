"""Nanoseconds per step of the native engine, beside a plain C loop of the same equations.

Run::

    python benchmarks/bench_native.py [--reps 15] [--no-pure-python]

Not a test: it asserts nothing about speed, it prints a table.

What is timed
-------------
``NativeEngine().run(system, x_exact, limit=...)``: one whole run of the
numba kernel (:func:`rths.simulation.native._run_kernel`) on the structure ``S``,
specimen ``P`` and actuator ``A`` tuples of :func:`rths.simulation.native.pack`, exactly
as :meth:`rths.simulation.run.PreparedRun.run` calls it. The first call of the session (JIT compilation, or loading numba's
on-disk cache) is made and discarded before any timing.

Beside it, ``benchmarks/c/rths_loop.c``: the same algorithms equation by
equation and in the same step order (CR predict / correct, the fractional
pure-delay ring buffer read, Bouc-Wen RK4 sub-stepping with
``nsub = ceil(|dx| / hmax)`` incl. the degradation and pinching branches),
compiled now with the system ``gcc -O2`` (no ``-ffast-math``; ``-ffp-contract=off``
so no a*b+c is fused into an FMA, which numba does not do either) into a shared
library and called through ctypes with the same packed arrays, through a
wrapper that allocates the same buffers as ``NativeEngine.run``.

Cases: specimens ``linear``, ``none`` and ``stiffness-significant``, pure delay
tau = 0 and 2 ms, no compensation, CR, dt = 1/1024 s, f = 1 Hz, zeta = 0.02,
m = 1 kg, u_y = (elastic peak) / 4.5 (ductility 3.4 to 4.1), under one 30 s seeded
synthetic motion (Kanai-Tajimi filtered white noise, trapezoidal envelope with
an exponential tail, PGA 3 m/s2).

Each case is timed ``--reps`` times, native and C interleaved; the table gives
the best and the median. ``C = native?`` gives the largest relative difference
between the C and the native summaries (all fields of
``rths.simulation.native.SUMMARY_FIELDS``; peak displacement and MAX abs error vs. the exact
run among them) and between their recorded histories (relative to each row's
peak): like for like means ~1e-10 or better (0 = bit for bit). Printed, never
asserted.

Optionally (default on) a subprocess with ``RTHS_PURE_PYTHON=1`` times a short
run (first ``--pure-seconds`` of the motion, best of 3) of the plain-Python
kernels to show the compiled/pure-Python speed-up.
"""

from __future__ import annotations

import argparse
import ctypes
import dataclasses
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
C_SOURCE = HERE / "c" / "rths_loop.c"

DT = 1.0 / 1024.0
DURATION = 30.0
FREQUENCY = 1.0
DAMPING = 0.02
MASS = 1.0
STRENGTH_RATIO = 4.5
SEED = 20240611
SPECIMENS = ("linear", "none", "stiffness-significant")
DELAYS = (0.0, 0.002)
CFLAGS = ("-O2", "-ffp-contract=off", "-shared", "-fPIC")
PURE_REPS = 3


def synthetic_motion(duration: float = DURATION, dt: float = DT, seed: int = SEED) -> np.ndarray:
    """Earthquake-like ground acceleration [m/s2]: seeded, filtered, enveloped white noise.

    Kanai-Tajimi filter (omega_g = 5 pi rad/s, zeta_g = 0.6) integrated
    semi-implicitly, envelope rising as t**2 over 2 s, strong phase to 12 s,
    then exp(-0.25 (t - 12)); scaled to a PGA of 3 m/s2.
    """
    n = int(round(duration / dt)) + 1
    w = np.random.default_rng(seed).standard_normal(n)
    wg, zg = 5.0 * math.pi, 0.6
    xg = vg = 0.0
    out = np.empty(n)
    for i in range(n):
        acc = -w[i] - 2.0 * zg * wg * vg - wg * wg * xg
        vg += dt * acc
        xg += dt * vg
        out[i] = -(2.0 * zg * wg * vg + wg * wg * xg)
    t = np.arange(n) * dt
    env = np.where(t < 2.0, (t / 2.0) ** 2, np.where(t < 12.0, 1.0, np.exp(-0.25 * (t - 12.0))))
    ag = out * env
    return ag * (3.0 / np.max(np.abs(ag)))


def build_cases(ag: np.ndarray) -> list[dict]:
    """Pack every (specimen, delay) case; the exact run comes from :func:`rths.simulation.run.prepare`."""
    from rths.physics.actuators import Actuator
    from rths.simulation.native import pack
    from rths.simulation.run import Specimen, Structure, prepare

    structure = Structure(FREQUENCY, DAMPING, MASS)
    cases = []
    for preset in SPECIMENS:
        if preset == "linear":
            specimen = Specimen("linear")
        else:
            specimen = Specimen(preset, strength_ratio=STRENGTH_RATIO)
        prepared = prepare(ag, DT, structure, specimen, "CR")
        for tau in DELAYS:
            actuator = Actuator(delay=tau, model="pure-delay", compensation="none")
            system = prepared.system.with_actuator(actuator)
            S, P, A = pack(system)
            cases.append(
                {
                    "specimen": preset,
                    "tau": tau,
                    "prepared": prepared,
                    "actuator": actuator,
                    "system": system,
                    "P": P,
                }
            )
    return cases


def case_key(case) -> str:
    return f"{case['specimen']}|{case['tau']!r}"


# ----------------------------------------------------------------------------- C loop


def compile_c(workdir: Path) -> ctypes.CDLL:
    """Compile ``c/rths_loop.c`` with the system gcc and load it."""
    gcc = shutil.which("gcc")
    if gcc is None:
        raise SystemExit("bench_native: no gcc on PATH, cannot build the C reference loop")
    lib = workdir / "librths_loop.so"
    cmd = [gcc, *CFLAGS, "-o", str(lib), str(C_SOURCE), "-lm"]
    subprocess.run(cmd, check=True)
    dll = ctypes.CDLL(str(lib))
    p = ctypes.POINTER(ctypes.c_double)
    i64 = ctypes.c_int64
    dll.rths_run.restype = None
    dll.rths_run.argtypes = [p, i64, p, p, p, p, i64, p, p, i64, p, i64, i64, ctypes.c_double, p]
    return dll


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


class CEngine:
    """The C loop behind the interface of :class:`rths.simulation.native.NativeEngine`."""

    name = "C"

    def __init__(self, dll: ctypes.CDLL):
        self.dll = dll

    def run(self, system, x_exact=None, record=False, limit=math.inf):
        """Same arguments as :meth:`rths.simulation.native.NativeEngine.run`; returns a RawRun."""
        from rths.physics import actuators
        from rths.simulation.native import HISTORY_ROWS, SUMMARY_FIELDS, RawRun, pack

        rows = len(HISTORY_ROWS)
        ag = np.ascontiguousarray(system.ground_acceleration, dtype=np.float64)
        n = ag.shape[0]
        S, P, A = (np.ascontiguousarray(t, dtype=np.float64) for t in pack(system))
        sent = np.zeros(actuators.history_length(A))
        raw = np.zeros(actuators.RAW_LENGTH)
        exact = np.empty(0) if x_exact is None else np.ascontiguousarray(x_exact, dtype=np.float64)
        history = np.zeros((rows, n if record else 0))
        out = np.zeros(len(SUMMARY_FIELDS))
        self.dll.rths_run(
            _ptr(ag),
            n,
            _ptr(S),
            _ptr(P),
            _ptr(A),
            _ptr(sent),
            sent.shape[0],
            _ptr(raw),
            _ptr(exact),
            exact.shape[0],
            _ptr(history),
            history.shape[0],
            history.shape[1],
            float(limit),
            _ptr(out),
        )
        summary = dict(zip(SUMMARY_FIELDS, out.tolist(), strict=True))
        summary["steps"] = int(summary["steps"])
        summary["stable"] = bool(summary["stable"])
        if record:
            return RawRun(summary, history[:, : summary["steps"]])
        return RawRun(summary, None)


# ----------------------------------------------------------------------------- timing


def _time_once(engine, ag, case) -> tuple[float, dict]:
    prepared = case["prepared"]
    t0 = time.perf_counter_ns()
    out = engine.run(case["system"], x_exact=prepared.exact_displacement, limit=prepared.limit)
    elapsed = time.perf_counter_ns() - t0
    return float(elapsed), out.summary


def relative_mismatch(a: dict, b: dict) -> float:
    """Largest |a - b| / max(|a|, |b|) over the summary fields (0 when equal)."""
    worst = 0.0
    for key, va in a.items():
        va, vb = float(va), float(b[key])
        if va == vb:
            continue
        scale = max(abs(va), abs(vb))
        worst = max(worst, abs(va - vb) / scale if scale > 0.0 else math.inf)
    return worst


def history_mismatch(native, c_engine, ag, case) -> float:
    """Largest |native - C| / max|native| over the rows of the recorded histories."""
    prepared = case["prepared"]
    kw = {"x_exact": prepared.exact_displacement, "limit": prepared.limit, "record": True}
    hn = native.run(case["system"], **kw).history
    hc = c_engine.run(case["system"], **kw).history
    if hn.shape != hc.shape:
        return math.inf
    worst = 0.0
    for row_n, row_c in zip(hn, hc, strict=True):
        scale = float(np.max(np.abs(row_n)))
        diff = float(np.max(np.abs(row_n - row_c)))
        if diff > 0.0:
            worst = max(worst, diff / scale if scale > 0.0 else math.inf)
    return worst


def substeps_per_step(case) -> float:
    """Mean number of RK4 sub-steps per step (nsub rule of the kernel) in the timed run."""
    from rths.physics.boucwen import LINEAR, P_KIND, P_SCALE, P_SUBSTEP

    P = case["P"]
    if P[P_KIND] == LINEAR:
        return 0.0
    raw = case["prepared"].run(case["actuator"], record=True)[1]
    dx = np.diff(raw.history[1]) / P[P_SCALE]
    nsub = np.where(dx == 0.0, 0, np.maximum(np.ceil(np.abs(dx) / P[P_SUBSTEP]), 1))
    return float(np.mean(nsub))


def bench(cases, ag, native, c_engine, reps: int) -> list[dict]:
    rows = []
    n = ag.shape[0]
    steps = n - 1
    for case in cases:
        _time_once(native, ag, case)  # warm-up: JIT / cache load, first-touch of buffers
        _time_once(c_engine, ag, case)
        t_native, t_c = [], []
        s_native = s_c = None
        for _ in range(reps):
            dt_n, s_native = _time_once(native, ag, case)
            dt_c, s_c = _time_once(c_engine, ag, case)
            t_native.append(dt_n / steps)
            t_c.append(dt_c / steps)
        rows.append(
            {
                "key": case_key(case),
                "specimen": case["specimen"],
                "tau_ms": 1e3 * case["tau"],
                "nsub": substeps_per_step(case),
                "native_best": min(t_native),
                "native_median": statistics.median(t_native),
                "c_best": min(t_c),
                "c_median": statistics.median(t_c),
                "ratio_best": min(t_native) / min(t_c),
                "ratio_median": statistics.median(t_native) / statistics.median(t_c),
                "mismatch": relative_mismatch(s_native, s_c),
                "hist_mismatch": history_mismatch(native, c_engine, ag, case),
                "peak_native": s_native["peak_displacement"],
                "peak_c": s_c["peak_displacement"],
                "maxerr_native": s_native["max_abs_error"],
                "maxerr_c": s_c["max_abs_error"],
                "ductility": (
                    None
                    if case["prepared"].yield_displacement is None
                    else s_native["peak_displacement"] / case["prepared"].yield_displacement
                ),
            }
        )
    return rows


# ----------------------------------------------------------------------------- pure Python


def pure_python_worker(seconds: float) -> None:
    """Run inside the ``RTHS_PURE_PYTHON=1`` subprocess: print ns/step per case as JSON."""
    from rths.physics import _kernel
    from rths.simulation.native import NativeEngine

    if not _kernel.PURE_PYTHON:
        raise SystemExit("pure-Python worker started without RTHS_PURE_PYTHON=1")
    ag = synthetic_motion()
    n = int(round(seconds / DT)) + 1
    cases = build_cases(ag)  # the exact runs here are pure Python too (30 s of motion)
    engine = NativeEngine()
    result = {}
    short = ag[:n]
    for case in cases:
        best = math.inf
        for _ in range(PURE_REPS):
            t0 = time.perf_counter_ns()
            engine.run(
                dataclasses.replace(case["system"], ground_acceleration=short),
                x_exact=case["prepared"].exact_displacement[:n],
                limit=case["prepared"].limit,
            )
            best = min(best, time.perf_counter_ns() - t0)
        result[case_key(case)] = best / (n - 1)
    print(json.dumps(result))


def pure_python_times(seconds: float) -> dict | None:
    env = dict(os.environ, RTHS_PURE_PYTHON="1")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--pure-python-worker", str(seconds)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        print(f"pure-Python run failed:\n{proc.stderr}", file=sys.stderr)
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------------- report


def cpu_model() -> str:
    """The processor's name (Linux), else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def print_table(rows, pure: dict | None, reps: int, steps: int) -> None:
    import numba

    import rths

    gcc_version = subprocess.run(
        ["gcc", "-dumpfullversion"], capture_output=True, text=True, check=False
    ).stdout.strip()
    print(
        f"rths {getattr(rths, '__version__', '?')}, numba {numba.__version__}, "
        f"numpy {np.__version__}, python {sys.version.split()[0]}, gcc {gcc_version} "
        f"({' '.join(CFLAGS[:2])})"
    )
    print(f"CPU: {cpu_model()} ({os.cpu_count()} logical CPUs)")
    print(
        f"{steps} steps (30 s at dt = 1/1024 s), CR, f = {FREQUENCY} Hz, zeta = {DAMPING}, "
        f"m = {MASS} kg, u_y = elastic peak / {STRENGTH_RATIO:g}; "
        f"{reps} repetitions, native and C interleaved"
    )
    print()
    head = (
        f"{'specimen':<22} {'tau':>4} {'mu':>5} {'RK4/st':>6} | "
        f"{'native ns/step':>15} | {'C ns/step':>13} | {'native/C':>11} | "
        f"{'C = native? (rel.)':>19}"
    )
    sub = (
        f"{'':<22} {'ms':>4} {'':>5} {'':>6} | {'best':>7} {'median':>7} | "
        f"{'best':>6} {'median':>6} | {'best':>5} {'med':>5} | {'summary':>9} {'history':>9}"
    )
    print(head)
    print(sub)
    print("-" * len(head))
    for r in rows:
        mu = "-" if r["ductility"] is None else f"{r['ductility']:.2f}"
        print(
            f"{r['specimen']:<22} {r['tau_ms']:>4g} {mu:>5} {r['nsub']:>6.3f} | "
            f"{r['native_best']:>7.1f} {r['native_median']:>7.1f} | "
            f"{r['c_best']:>6.1f} {r['c_median']:>6.1f} | "
            f"{r['ratio_best']:>5.2f} {r['ratio_median']:>5.2f} | "
            f"{r['mismatch']:>9.1e} {r['hist_mismatch']:>9.1e}"
        )
    print()
    print("C vs native summary (peak displacement [m], MAX abs error vs. the exact run [m]):")
    for r in rows:
        print(
            f"  {r['specimen']:<22} tau={r['tau_ms']:g} ms: peak {r['peak_native']:.17g} / "
            f"{r['peak_c']:.17g}, max|e| {r['maxerr_native']:.17g} / {r['maxerr_c']:.17g}"
        )
    for name, field in (("summary", "mismatch"), ("history", "hist_mismatch")):
        worst = max(r[field] for r in rows)
        verdict = (
            "bit for bit" if worst == 0.0 else ("<= 1e-10: OK" if worst <= 1e-10 else "MISMATCH")
        )
        print(f"  largest relative {name} difference: {worst:.3g} ({verdict})")
    met = sum(r["ratio_best"] <= 2.0 for r in rows)
    print(f"  goal native within 2x of C (best-of ratio): met in {met}/{len(rows)} cases")
    if pure:
        print()
        print("RTHS_PURE_PYTHON=1 (subprocess, short run), ns/step and compiled speed-up:")
        for r in rows:
            if r["key"] in pure:
                t = pure[r["key"]]
                print(
                    f"  {r['specimen']:<22} tau={r['tau_ms']:g} ms: {t:>10.0f} ns/step, "
                    f"native is {t / r['native_best']:>6.0f}x faster"
                )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=15, help="timed repetitions per case")
    parser.add_argument(
        "--no-pure-python", action="store_true", help="skip the RTHS_PURE_PYTHON=1 run"
    )
    parser.add_argument(
        "--pure-seconds", type=float, default=2.0, help="length of the pure-Python run [s]"
    )
    parser.add_argument(
        "--pure-python-worker", type=float, metavar="SECONDS", help=argparse.SUPPRESS
    )
    args = parser.parse_args(argv)
    if args.pure_python_worker is not None:
        pure_python_worker(args.pure_python_worker)
        return

    from rths.simulation.native import NativeEngine

    ag = synthetic_motion()
    cases = build_cases(ag)  # also the first (JIT / cache-load) call of the kernel
    with tempfile.TemporaryDirectory(prefix="rths-bench-") as tmp:
        dll = compile_c(Path(tmp))
        rows = bench(cases, ag, NativeEngine(), CEngine(dll), args.reps)
    pure = None if args.no_pure_python else pure_python_times(args.pure_seconds)
    print_table(rows, pure, args.reps, ag.shape[0] - 1)


if __name__ == "__main__":
    main()
