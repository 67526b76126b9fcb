"""A run-step through rths's three single-system FMUs, against the native engine.

Run::

    python benchmarks/bench_single_fmus.py [--duration 10] [--reps 3]

Not a test: it asserts nothing about speed, it prints one table. Each row
is ``FmuEngine().run(system, x_exact, limit=...)`` (the compiled master,
Gauss-Seidel, no history) and ``NativeEngine().run`` of the same system, timed
in the same process (best of REPS, after a discarded first run), in µs per
run-step, and their ratio. The FMUs are those ``rths.fmi.build.ensure_fmus``
gives: with a C compiler and numba, rths's FMI export layer and the slaves'
compiled fast step (``RTHS_FMI_FAST_STEP=0`` switches the fast step off,
``RTHS_FMI_BRIDGE=0`` gives pythonfmu's binary: run it once each way to
compare). The summaries of the two engines are compared too (``same``).

Cases: specimens ``linear``, ``none``, ``stiffness-significant``; pure delay
8 ms, and the servo-hydraulic plant (linear specimen); CR, dt = 1/1024 s,
f = 1 Hz, the seeded synthetic motion of ``bench_cosim.py``.
"""

from __future__ import annotations

import argparse
import os

from bench_cosim import DT, best_of, make_system, motion

from rths.fmi.engine import FmuEngine
from rths.physics.actuators import Actuator
from rths.simulation.native import NativeEngine
from rths.simulation.system import ResolvedSpecimen, System


def cases(ag):
    """(label, System) of the table's rows."""
    out = [
        (f"{p}, 8 ms", make_system(ag, p, 0.008))
        for p in ("linear", "none", "stiffness-significant")
    ]
    linear = out[0][1]
    plant = Actuator(0.0, model="servo-hydraulic")
    out.append(
        (
            "servo-hydraulic, linear",
            System(
                linear.structure, ResolvedSpecimen.linear(linear.structure), plant, "CR", DT, ag
            ),
        )
    )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=10.0, help="motion duration [s]")
    parser.add_argument("--reps", type=int, default=3, help="best of REPS timings")
    args = parser.parse_args()
    ag = motion(args.duration)
    n = len(ag)
    native, fmu = NativeEngine(), FmuEngine()
    flags = {k: os.environ.get(k, "1") for k in ("RTHS_FMI_BRIDGE", "RTHS_FMI_FAST_STEP")}
    print(f"{n} steps per run; {flags}; load {os.getloadavg()[0]:.2f}")
    print(f"{'case':28} {'native us':>10} {'fmu us':>10} {'ratio':>8}  same")
    for label, system in cases(ag):
        want = native.run(system).summary
        got = fmu.run(system).summary
        t_native = best_of(lambda s=system: native.run(s), args.reps) / n * 1e6
        t_fmu = best_of(lambda s=system: fmu.run(s), args.reps) / n * 1e6
        print(f"{label:28} {t_native:10.3f} {t_fmu:10.3f} {t_fmu / t_native:7.1f}x  {got == want}")


if __name__ == "__main__":
    main()
