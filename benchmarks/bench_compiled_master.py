"""Microseconds per communication step of the compiled master loop beside the Python loop.

Run::

    python benchmarks/bench_compiled_master.py [--duration 30] [--reps 3]

Not a test: it asserts nothing about speed, it prints tables.

What is timed
-------------
``CosimSystem.run(ag, coupling, x_exact, record=False, compiled=...)`` after
``configure``: the step loop only, once as the Python loop
(the interpreted twin of :func:`rths.fmi.steploop.run_system`, nine ctypes
calls per step) and once as the compiled loop (the same function compiled by
numba, calling the FMI functions through their addresses). Both with rths's pythonfmu FMUs and with the C FMUs of
``c/fmus/rths_c_fmu.c`` (the equations of ``c/rths_loop.c``, built now with
the system compiler against fmpy's FMI 2.0 headers, see ``c_fmus.py``).

*master alone*: the same loops with every hot-loop FMI function replaced by
``c/fmus/noop_fmi.c`` (fmi2SetReal/fmi2GetReal/fmi2DoStep returning fmi2OK at
once), so what is left is the master's own work per step: for the compiled
loop nine indirect calls and its bookkeeping; for the Python loop the Python
statements and nine ctypes calls.

*whole run vs native*: ``configure`` + compiled ``run`` (what ``FmuEngine.run``
does, without the dict conversions) against ``NativeEngine().run`` of the
same system, ratio in the same process and minute; *configure* is the C FMUs'
fmi2Reset ... fmi2ExitInitializationMode through fmpy, once per run.

The first run of everything (FMU extraction, numba compilation or cache
load) is made and discarded before any timing; every figure is the best of
``--reps``. The machine's load average is printed: other processes on the
machine inflate every figure, the ratios less.

Cases: specimens ``linear``, ``none`` and ``stiffness-significant``, pure
delay 0 and 8 ms, no compensation, CR, dt = 1/1024 s, f = 1 Hz, zeta = 0.02,
m = 1 kg, u_y = elastic peak / 4, one seeded synthetic motion (filtered white
noise, PGA 3 m/s2), Gauss-Seidel; Jacobi for one case.
"""

from __future__ import annotations

import argparse
import ctypes
import math
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import c_fmus  # noqa: E402
from bench_cosim import best_of, make_system, motion  # noqa: E402  (the same cases)

from rths.fmi import compiled  # noqa: E402
from rths.fmi.engine import fmu_parameters, get_system  # noqa: E402
from rths.fmi.master import CosimSystem  # noqa: E402
from rths.physics.actuators import Actuator  # noqa: E402
from rths.simulation.native import NativeEngine  # noqa: E402

DT = 1.0 / 1024.0
SPECIMENS = ("linear", "none", "stiffness-significant")
DELAYS = (0.0, 0.008)


def loop_seconds(cosim, params, ag, exact, coupling, flag, reps) -> float:
    """Best seconds of the step loop alone (configured before each repetition)."""
    best = math.inf
    for _ in range(reps + 1):  # the first is the warm-up
        cosim.configure(params)
        t0 = time.perf_counter()
        cosim.run(ag, coupling, exact, False, math.inf, compiled=flag)
        best = min(best, time.perf_counter() - t0)
    return best


def whole_seconds(cosim, params, ag, exact, reps) -> float:
    def one():
        cosim.configure(params)
        cosim.run(ag, "gauss-seidel", exact, False, math.inf, compiled=True)

    one()
    return best_of(one, reps)


def master_alone(cosim, params, ag, exact, noop, reps) -> tuple[float, float]:
    """Seconds of (Python loop, compiled loop) with no-op FMI functions."""
    cosim.configure(params)
    plan = cosim._make_tables(True)  # the compiled step's tables, FMI functions replaced
    addresses = [
        compiled.function_address(noop, name)
        for name in ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep")
    ]
    plan.fn[:9] = addresses * 3
    saved_plan, cosim._plan = cosim._plan, plan
    try:
        t_compiled = best_of(
            lambda: cosim.run(ag, "gauss-seidel", exact, False, math.inf, compiled=True), reps
        )
    finally:
        cosim._plan = saved_plan
    lib = ctypes.PyDLL(noop._name)  # as FmuInstance: calls keep the GIL
    do_step = lib.fmi2DoStep
    do_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    saved = []
    for inst in (cosim.structure, cosim.actuator, cosim.specimen):
        saved.append((inst, inst.set_real, inst.get_real, inst.do_step))
        inst.set_real, inst.get_real, inst.do_step = lib.fmi2SetReal, lib.fmi2GetReal, do_step
    try:
        t_python = best_of(
            lambda: cosim.run(ag, "gauss-seidel", exact, False, math.inf, compiled=False), reps
        )
    finally:
        for inst, s, g, d in saved:
            inst.set_real, inst.get_real, inst.do_step = s, g, d
    return t_python, t_compiled


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=30.0, help="motion length [s]")
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args(argv)
    if not compiled.AVAILABLE:
        raise SystemExit("bench_compiled_master: numba is not importable")
    if c_fmus.compiler() is None:
        raise SystemExit("bench_compiled_master: no C compiler (gcc or cc) on PATH")

    ag = motion(args.duration)
    n = ag.size
    us = 1e6 / n
    native = NativeEngine()
    tmp = tempfile.TemporaryDirectory(prefix="rths-bench-c-")
    c_cosim = CosimSystem(c_fmus.build_c_fmus(tmp.name))
    noop = c_fmus.build_noop_library(tmp.name)
    py_cosim = get_system()
    print(
        f"{n} steps ({args.duration:g} s at 1/dt = {1 / DT:g} Hz), best of {args.reps}; "
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores"
    )

    print("\nus per communication step, step loop only (Gauss-Seidel unless noted):")
    head = (
        f"{'case':<32}{'pythonfmu: _loop':>18}{'compiled':>10}{'x':>6}"
        f"{'C FMUs: _loop':>15}{'compiled':>10}{'x':>6}"
    )
    print(head)
    print("-" * len(head))
    cases = [(p, d, "gauss-seidel") for p in SPECIMENS for d in DELAYS]
    cases.append(("none", 0.008, "jacobi"))
    rows = []
    for preset, delay, coupling in cases:
        system = make_system(ag, preset, delay)
        if coupling == "jacobi":
            system = system.with_actuator(Actuator(delay - 2 * DT))
        exact = native.run(system.with_actuator(Actuator()), record=True).history[0]
        p_params, c_params = fmu_parameters(system), c_fmus.c_parameters(system)
        t = [
            loop_seconds(py_cosim, p_params, ag, exact, coupling, False, args.reps),
            loop_seconds(py_cosim, p_params, ag, exact, coupling, True, args.reps),
            loop_seconds(c_cosim, c_params, ag, exact, coupling, False, args.reps),
            loop_seconds(c_cosim, c_params, ag, exact, coupling, True, args.reps),
        ]
        label = f"{preset} tau={delay * 1e3:g} ms" + (" jacobi" if coupling == "jacobi" else "")
        print(
            f"{label:<32}{t[0] * us:>18.3f}{t[1] * us:>10.3f}{t[0] / t[1]:>6.1f}"
            f"{t[2] * us:>15.3f}{t[3] * us:>10.3f}{t[2] / t[3]:>6.1f}"
        )
        rows.append((label, system, exact, p_params, c_params))

    print("\nmaster alone (no-op fmi2SetReal/fmi2GetReal/fmi2DoStep), us per step:")
    t_py, t_cc = master_alone(c_cosim, rows[0][4], ag, rows[0][2], noop, args.reps)
    print(f"  Python _loop   {t_py * us:8.3f}")
    print(f"  compiled loop  {t_cc * us:8.3f}   (goal <= 0.5)")

    print("\nwhole run (configure + compiled run) against NativeEngine().run, same process:")
    head = (
        f"{'case':<32}{'native us/step':>15}{'C FMUs':>10}{'ratio':>7}"
        f"{'configure us/run':>18}{'pythonfmu':>11}{'ratio':>7}"
    )
    print(head)
    print("-" * len(head))
    for label, system, exact, p_params, c_params in rows:
        native.run(system, x_exact=exact)
        t_n = best_of(lambda s=system, e=exact: native.run(s, x_exact=e), args.reps)
        t_c = whole_seconds(c_cosim, c_params, ag, exact, args.reps)
        t_conf = best_of(lambda p=c_params: c_cosim.configure(p), args.reps)
        t_p = whole_seconds(py_cosim, p_params, ag, exact, args.reps)
        print(
            f"{label:<32}{t_n * us:>15.3f}{t_c * us:>10.3f}{t_c / t_n:>7.2f}"
            f"{t_conf * 1e6:>18.0f}{t_p * us:>11.3f}{t_p / t_n:>7.1f}"
        )
    print(f"\nload average at the end {os.getloadavg()[0]:.2f}")
    tmp.cleanup()


if __name__ == "__main__":
    main()
