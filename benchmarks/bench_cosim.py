"""Microseconds per communication step of the FMU co-simulation, beside the native engine.

Run::

    python benchmarks/bench_cosim.py [--duration 30] [--reps 3]

Not a test: it asserts nothing about speed, it prints tables.

What is timed
-------------
``FmuEngine().run(system, x_exact, limit=...)`` exactly as
:meth:`rths.simulation.run.PreparedRun.run` calls it (no histories): the three
FMUs reset and initialised, then one communication step per sample through
fmpy's low-level FMI 2.0 functions (Gauss-Seidel; Jacobi for comparison).
The first run of a configuration (FMU extraction and instantiation, numba
JIT of the native engine) is made and discarded before any timing.

Split of a step
---------------
*master* is the master's own Python work per step: the same loop with every
FMI function replaced by a Python function that returns ``fmi2OK`` at once
(so it includes the cost of making nine Python calls, an upper bound of the
master's share). It is the Python loop's (``compiled=False``), while the
timed runs use the compiled loop, the default (:mod:`rths.fmi.compiled`, whose
own cost ``bench_compiled_master.py`` measures), so it overstates the share.
*FMI calls* is the rest: ctypes, pythonfmu's C++ and Python
layers and the FMUs' own Python (the physics kernels in plain Python). The
per-FMU table times each FMU's ``fmi2SetReal``/``fmi2DoStep``/``fmi2GetReal``
in isolation with the inputs of a real run replayed.

Lanes: with ``--lanes 1,8,64`` (the default) a last table gives the design
batches run through (``bench_lanes.py``): us per run-step of the lane FMUs at
each L against native, with the master's share, and the C FMUs through the
compiled master.

Target (from the project plan): 44 components x ~15 runs x 30 s at 1024 Hz,
about 20 M steps, through the FMU engine in 10 min on 2 cores, i.e. at most
60 us per step per process with 2 processes.

Cases: specimens ``linear``, ``none`` and ``stiffness-significant``, pure
delay 0 and 8 ms, no compensation, CR, dt = 1/1024 s, f = 1 Hz, zeta = 0.02,
m = 1 kg, u_y = elastic peak / 4, one seeded synthetic motion (filtered white
noise, PGA 3 m/s2).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from rths.fmi.engine import FmuEngine, fmu_parameters
from rths.physics import boucwen
from rths.physics.actuators import Actuator
from rths.simulation.native import NativeEngine
from rths.simulation.system import ResolvedSpecimen, Structure, System

DT = 1.0 / 1024.0
TARGET_STEPS = 44 * 15 * 30 * 1024
TARGET_SECONDS = 600.0
PROCESSES = 2


def motion(duration: float, seed: int = 7) -> np.ndarray:
    """Filtered white noise with a trapezoidal envelope [m/s2], PGA 3 m/s2."""
    rng = np.random.default_rng(seed)
    n = int(round(duration / DT)) + 1
    t = np.arange(n) * DT
    w = rng.standard_normal(n)
    wg, zg = 2 * math.pi * 1.5, 0.6
    y = np.zeros(n)
    yd = 0.0
    for i in range(1, n):
        ydd = -2 * zg * wg * yd - wg * wg * y[i - 1] + w[i - 1]
        yd += DT * ydd
        y[i] = y[i - 1] + DT * yd
    acc = -(2 * zg * wg * np.gradient(y, DT) + wg * wg * y)
    env = np.clip(t / 2.0, 0, 1) * np.clip((t[-1] - t) / 5.0, 0, 1)
    acc *= env
    return acc * (3.0 / np.max(np.abs(acc)))


def make_system(ag: np.ndarray, preset: str, delay: float) -> System:
    structure = Structure(1.0, 0.02, 1.0)
    elastic = NativeEngine().run(
        System(structure, ResolvedSpecimen.linear(structure), Actuator(), "CR", DT, ag)
    )
    uy = elastic.summary["peak_displacement"] / 4.0
    specimen = ResolvedSpecimen(
        preset, boucwen.PRESETS[preset], structure.stiffness, structure.omega, uy
    )
    return System(structure, specimen, Actuator(delay), "CR", DT, ag)


def best_of(fn, reps: int) -> float:
    best = math.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def master_only(engine: FmuEngine, system_: System, exact, reps: int) -> float:
    """Seconds of one run with every hot-loop FMI function a Python no-op."""
    system = engine.system()
    ag = system_.ground_acceleration
    engine.run(system_, x_exact=exact)  # configured, outputs at t_0 in the buffer

    def ok(*args):
        return 0

    saved = []
    for inst in (system.structure, system.actuator, system.specimen):
        saved.append((inst, inst.set_real, inst.do_step, inst.get_real))
        inst.set_real = inst.do_step = inst.get_real = ok
    try:
        return best_of(
            lambda: system.run(ag, "gauss-seidel", exact, False, math.inf, compiled=False), reps
        )
    finally:
        for inst, s, d, g in saved:
            inst.set_real, inst.do_step, inst.get_real = s, d, g


def per_fmu(
    engine: FmuEngine, system_: System, steps: int
) -> dict[str, tuple[float, float, float]]:
    """us per call of set/doStep/get of each FMU, replaying a real run's inputs."""
    import ctypes

    ag = system_.ground_acceleration
    raw = engine.run(system_, record=True)
    hist = raw.history
    system = engine.system()
    out = {}
    cases = (
        ("Structure", system.structure, "ground_acceleration", None, "displacement"),
        ("Actuator", system.actuator, "command", 0, "measured_displacement"),
        ("Specimen", system.specimen, "displacement", 1, "restoring_force"),
    )
    for name, inst, input_name, row, output in cases:
        engine.run(system_)  # reset and initialise everything again
        inst.initialize(fmu_parameters(system_)[inst.instance_name])
        vin, nin = inst.refs(input_name)
        vout, nout = inst.refs(output)
        values = ag[:steps] if row is None else hist[row, 1 : steps + 1]
        val = (ctypes.c_double * 1)()
        res = (ctypes.c_double * 1)()
        c = inst.component
        t_set = t_step = t_get = 0.0
        for i, v in enumerate(values.tolist()):
            val[0] = v
            t0 = time.perf_counter()
            inst.set_real(c, vin, nin, val)
            t1 = time.perf_counter()
            inst.do_step(c, i * DT, DT, 1)
            t2 = time.perf_counter()
            inst.get_real(c, vout, nout, res)
            t3 = time.perf_counter()
            t_set += t1 - t0
            t_step += t2 - t1
            t_get += t3 - t2
        n = len(values)
        out[name] = (t_set / n * 1e6, t_step / n * 1e6, t_get / n * 1e6)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=30.0, help="motion duration [s]")
    parser.add_argument("--reps", type=int, default=3, help="best of REPS timings")
    parser.add_argument(
        "--lanes",
        default="1,8,64",
        help="lane counts L of the lane-FMU table (bench_lanes.py; empty: skip it)",
    )
    args = parser.parse_args()
    ag = motion(args.duration)
    n = ag.size
    steps = n - 1
    gs, jac, native = FmuEngine(), FmuEngine("jacobi"), NativeEngine()
    print(f"motion: {args.duration:g} s at 1024 Hz = {steps} steps; best of {args.reps}\n")
    header = (
        f"{'specimen':<22} {'delay':>6} {'GS us/step':>11} {'master':>8} {'FMI calls':>10} "
        f"{'master %':>9} {'Jacobi':>8} {'native':>8} {'FMU/native':>11}"
    )
    print(header)
    print("-" * len(header))
    worst = 0.0
    for preset in ("linear", "none", "stiffness-significant"):
        for delay in (0.0, 0.008):
            sy = make_system(ag, preset, delay)
            exact = native.run(sy.with_actuator(Actuator()), record=True).history[0]
            native.run(sy, x_exact=exact)  # JIT / cache load
            gs.run(sy, x_exact=exact)  # extraction, instantiation
            t_gs = best_of(lambda sy=sy, e=exact: gs.run(sy, x_exact=e), args.reps)
            t_j = best_of(lambda sy=sy, e=exact: jac.run(sy, x_exact=e), args.reps)
            t_n = best_of(lambda sy=sy, e=exact: native.run(sy, x_exact=e), args.reps)
            t_m = master_only(gs, sy, exact, args.reps)
            us = t_gs / steps * 1e6
            um = t_m / steps * 1e6
            worst = max(worst, us)
            print(
                f"{preset:<22} {delay * 1e3:>4g}ms {us:>11.2f} {um:>8.2f} {us - um:>10.2f} "
                f"{100 * um / us:>8.1f}% {t_j / steps * 1e6:>8.2f} {t_n / steps * 1e6:>8.3f} "
                f"{t_gs / t_n:>10.0f}x"
            )
    print("\nper FMU, us per call (stiffness-significant, 8 ms), inputs of a real run replayed:")
    sy = make_system(ag, "stiffness-significant", 0.008)
    for name, (a, b, c) in per_fmu(gs, sy, min(steps, 20000)).items():
        print(f"  {name:<10} fmi2SetReal {a:6.2f}   fmi2DoStep {b:6.2f}   fmi2GetReal {c:6.2f}")
    minutes = TARGET_STEPS * worst * 1e-6 / PROCESSES / 60.0
    print(
        f"\ntarget: {TARGET_STEPS / 1e6:.1f} M steps on {PROCESSES} processes in "
        f"{TARGET_SECONDS / 60:g} min needs <= {TARGET_SECONDS * PROCESSES / TARGET_STEPS * 1e6:.0f} us/step; "
        f"slowest case here {worst:.1f} us/step -> {minutes:.1f} min"
    )
    if args.lanes:
        lane_table([int(v) for v in args.lanes.split(",")], min(args.duration, 10.0), args.reps)


def lane_table(lane_counts, duration: float, reps: int) -> None:
    """The design studies run through: lane FMUs (L systems per FMU call, the
    compiled lane master, the FMI bridge's fast paths), and the C FMUs through the
    compiled master; figures from ``bench_lanes.py``'s functions, in this run."""
    import bench_lanes

    rows = bench_lanes.lane_figures(lane_counts, duration, reps)
    print(f"\nlane FMUs, us per run-step ({duration:g} s Bouc-Wen runs), against native:")
    print(f"{'L':>4} {'native':>8} {'lanes':>8} {'ratio':>7} {'master':>8} {'share':>6}")
    for L, row in rows.items():
        master = row.get("master_us", float("nan"))
        print(
            f"{L:>4} {row['native_us']:8.3f} {row['lanes_us']:8.3f} "
            f"{row['lanes_us'] / row['native_us']:6.1f}x {master:8.3f} "
            f"{100 * master / row['lanes_us']:5.0f}%"
        )
    c_rows = bench_lanes.c_fmu_figures(duration, reps)
    if c_rows:
        print("\nC FMUs (single system, compiled master), us per step, against native:")
        for r in c_rows:
            print(
                f"  {r['case']:<28}{r['native_us']:8.3f}{r['c_us']:8.3f}"
                f"{r['c_us'] / r['native_us']:6.2f}x  master {r['master_us']:.3f}"
            )


if __name__ == "__main__":
    main()
