"""Cost per step of the servo-hydraulic actuator: native engine, and the C FMU alone.

Run::

    python benchmarks/bench_servohydraulic.py [--reps 9] [--seconds 30]

Not a test: it prints figures, asserts nothing.

What is timed
-------------
* ``NativeEngine().run(system)``: one whole run (compiled kernel) of a 1 Hz,
  2 % structure with the ``linear`` and ``stiffness-significant`` (R = 4)
  specimens under a 30 s seeded synthetic motion (the one of
  ``bench_native.py``), with the pure-delay actuator (tau = 2 ms) and with the
  servo-hydraulic plant (nominal, no extra delay); best and median of
  ``--reps`` runs, in ns per step.
* ``ServoHydraulic.fmu`` (the C plant) stepped alone from Python through
  fmpy's FMU2Slave: per step one fmi2SetReal (command, restoring_force), one
  fmi2DoStep and one fmi2GetReal, in µs per step; beside it the Python
  Actuator.fmu (pythonfmu) doing the same with ``model = servo-hydraulic``.
  Needs a C compiler for the C FMU (skipped with a note otherwise).
* A whole co-simulation run (rths's master, Gauss-Seidel, 10 s of the motion,
  stiffness-significant specimen) with the Python Actuator.fmu
  (``servo-hydraulic``) and with ServoHydraulic.fmu as the actuator, in µs
  per step; the C plant also as the FMI 3.0 ServoHydraulic3.fmu (through the
  numba cfunc shims of ``rths.fmi.compiled.fmi3_shims``), each C plant with
  the compiled loop (default) and the Python loop (``compiled=False``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_native import DT, synthetic_motion  # noqa: E402


def _time(func, reps: int) -> list[float]:
    func()  # JIT / warm-up
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        func()
        out.append(time.perf_counter() - t0)
    return out


def native(ag: np.ndarray, reps: int) -> None:
    from rths.physics.actuators import Actuator
    from rths.simulation.native import NativeEngine
    from rths.simulation.run import Specimen, Structure, prepare

    engine = NativeEngine()
    print(f"native engine, {ag.size} steps (dt = 1/1024 s)")
    print(f"{'specimen':<22} {'actuator':<26} {'best ns/step':>12} {'median':>8}")
    for preset in ("linear", "stiffness-significant"):
        specimen = Specimen(preset) if preset == "linear" else Specimen(preset, strength_ratio=4.0)
        prepared = prepare(ag, DT, Structure(1.0, 0.02, 1.0), specimen, "CR")
        for label, actuator in (
            ("pure-delay 2 ms", Actuator(0.002)),
            ("servo-hydraulic", Actuator(0.0, "servo-hydraulic")),
        ):
            system = prepared.system.with_actuator(actuator)
            times = _time(lambda s=system: engine.run(s), reps)
            best = min(times) / ag.size * 1e9
            med = statistics.median(times) / ag.size * 1e9
            print(f"{preset:<22} {label:<26} {best:12.1f} {med:8.1f}")


def _slave(path: Path, parameters: dict):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(path))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(
        guid=md.guid,
        unzipDirectory=extract(str(path)),
        modelIdentifier=md.coSimulation.modelIdentifier,
        instanceName="bench",
    )
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    reals = {k: v for k, v in parameters.items() if not isinstance(v, str)}
    strings = {k: v for k, v in parameters.items() if isinstance(v, str)}
    if reals:
        slave.setReal([vr[k] for k in reals], list(reals.values()))
    if strings:
        slave.setString([vr[k] for k in strings], list(strings.values()))
    slave.exitInitializationMode()
    return slave, vr


def fmu_alone(n: int, reps: int) -> None:
    from rths.errors import RthsInputError
    from rths.fmi import build

    rng = np.random.default_rng(0)
    commands = (np.cumsum(rng.normal(size=n)) * 1e-5).tolist()
    cases = []
    try:
        cases.append(("ServoHydraulic.fmu (C)", build.servohydraulic_fmu(), {}))
    except RthsInputError as exc:
        print(f"C FMU skipped: {exc}")
    cases.append(
        ("Actuator.fmu (pythonfmu)", build.ensure_fmus()["Actuator"], {"model": "servo-hydraulic"})
    )
    print(f"\nFMU stepped alone from Python (fmpy FMU2Slave), {n} steps")
    print(f"{'FMU':<26} {'best µs/step':>12} {'median':>8}")
    for label, path, parameters in cases:
        times = []
        for _ in range(reps):
            slave, vr = _slave(path, parameters)
            vin = [vr["command"], vr["restoring_force"]]
            vout = [vr["measured_displacement"]]
            set_real, do_step, get_real = slave.setReal, slave.doStep, slave.getReal
            t0 = time.perf_counter()
            for i in range(1, n):
                set_real(vin, [commands[i], 0.0])
                do_step(currentCommunicationPoint=(i - 1) * DT, communicationStepSize=DT)
                get_real(vout)
            times.append(time.perf_counter() - t0)
            slave.terminate()
            slave.freeInstance()
        best = min(times) / (n - 1) * 1e6
        med = statistics.median(times) / (n - 1) * 1e6
        print(f"{label:<26} {best:12.2f} {med:8.2f}")


def cosim(ag: np.ndarray, reps: int) -> None:
    from rths.errors import RthsInputError
    from rths.fmi import build
    from rths.fmi.engine import fmu_parameters
    from rths.fmi.master import CosimSystem
    from rths.physics.actuators import Actuator
    from rths.simulation.run import Specimen, Structure, prepare

    prepared = prepare(
        ag, DT, Structure(1.0, 0.02, 1.0), Specimen("stiffness-significant", strength_ratio=4.0)
    )
    system = prepared.system.with_actuator(Actuator(0.0, "servo-hydraulic"))
    parameters = fmu_parameters(system)
    fmus = build.ensure_fmus()
    cases = [("Actuator.fmu (pythonfmu)", fmus["Actuator"], parameters, None)]
    try:
        c_parameters = {**parameters, "actuator": dict(parameters["actuator"])}
        for name in ("model", "compensation", "compensation_delay"):
            del c_parameters["actuator"][name]
        plant = build.servohydraulic_fmu()
        cases.append(("ServoHydraulic.fmu (C)", plant, c_parameters, None))
        cases.append(("  the same, Python loop", plant, c_parameters, False))
        plant3 = build.servohydraulic_fmu(fmi_version=3)
        cases.append(("ServoHydraulic3.fmu (FMI 3)", plant3, c_parameters, None))
        cases.append(("  the same, Python loop", plant3, c_parameters, False))
    except RthsInputError as exc:
        print(f"C FMU skipped: {exc}")
    print(f"\nco-simulation run (Gauss-Seidel, {ag.size} steps), actuator:")
    print(f"{'FMU':<28} {'best µs/step':>12} {'median':>8}")
    for label, path, params, compiled in cases:
        cs = CosimSystem({**fmus, "Actuator": path})
        times = []
        for _ in range(reps):
            cs.configure(params)
            t0 = time.perf_counter()
            cs.run(system.ground_acceleration, compiled=compiled)
            times.append(time.perf_counter() - t0)
        print(
            f"{label:<28} {min(times) / ag.size * 1e6:12.2f} "
            f"{statistics.median(times) / ag.size * 1e6:8.2f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=9)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--fmu-steps", type=int, default=20000)
    args = parser.parse_args()
    ag = synthetic_motion(duration=args.seconds)
    native(ag, args.reps)
    fmu_alone(args.fmu_steps, max(3, args.reps // 3))
    cosim(ag[: int(10.0 / DT)], max(3, args.reps // 3))


if __name__ == "__main__":
    main()
