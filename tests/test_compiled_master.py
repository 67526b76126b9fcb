"""The step loop (rths.fmi.steploop) compiled against its interpreted twin and the native engine.

Every comparison is exact: the compiled loop makes the same FMI calls in the
same order and the same floating-point operations: it is the same source.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import synthetic_motion

from rths.fmi import build as fmus
from rths.fmi import compiled
from rths.fmi import ssp as fmi_ssp
from rths.fmi.engine import fmu_parameters
from rths.fmi.instance import CosimError
from rths.fmi.master import CosimSystem
from rths.physics.actuators import Actuator
from rths.physics.boucwen import PRESETS
from rths.simulation.native import HISTORY_ROWS, NativeEngine
from rths.simulation.run import Specimen
from rths.simulation.system import ResolvedSpecimen, Structure, System

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import c_fmus  # noqa: E402

pytestmark = [
    pytest.mark.fmu,
    pytest.mark.cc,
    pytest.mark.skipif(not compiled.AVAILABLE, reason="numba is not importable"),
]

DT = 1.0 / 1024.0
ROWS = ("displacement", "measured_displacement", "restoring_force", "velocity", "acceleration")


@pytest.fixture(scope="module")
def motion():
    return synthetic_motion(duration=1.5, dt=DT, seed=11, pga_g=0.5)


@pytest.fixture(scope="module")
def cosim(fmu_paths):
    return CosimSystem(fmu_paths)


def make_system(ag, preset="none", actuator=None, integrator="CR", f=1.0, uy=0.003):
    structure = Structure(f, 0.02, 1.0)
    specimen = ResolvedSpecimen(preset, PRESETS[preset], structure.stiffness, structure.omega, uy)
    return System(structure, specimen, actuator or Actuator(0.006), integrator, DT, ag)


def both_loops(cosim, parameters, ag, coupling="gauss-seidel", **kwargs):
    """(Python loop, compiled loop) runs of the same configured system."""
    out = []
    for flag in (False, True):
        cosim.configure(parameters)
        out.append(cosim.run(ag, coupling, compiled=flag, **kwargs))
    return out


def assert_identical(a, b):
    for field in dataclasses.fields(a):
        if field.name == "history":
            continue
        va, vb = getattr(a, field.name), getattr(b, field.name)
        assert type(va) is type(vb), field.name
        assert va == vb or (va != va and vb != vb), field.name  # NaN == NaN here
    assert (a.history is None) == (b.history is None)
    if a.history is not None:
        assert a.history.keys() == b.history.keys()
        for row in a.history:
            assert np.array_equal(a.history[row], b.history[row], equal_nan=True), row


def test_runs_compiled_by_default(cosim):
    assert cosim.compiled is True


@pytest.mark.parametrize(
    "scale, frequency, limit, refused",
    [
        (1.0, 6.0, 0.05, False),  # |x| beyond the limit
        (1e290, 20.0, math.inf, True),  # the structure refuses a step: a non-finite a
        (1e300, 20.0, math.inf, False),  # r overflows first
    ],
    ids=["limit", "refused-step", "overflow"],
)
@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_unstable_runs_stop_at_the_same_step(cosim, coupling, scale, frequency, limit, refused):
    # 20 ms of delay on a stiff linear structure: negative damping, the run diverges
    ag = synthetic_motion(duration=2.0, dt=DT, seed=5, pga_g=0.6) * scale
    system = make_system(ag, "linear", Actuator(0.02), f=frequency)
    for record in (False, True):
        runs, refusals = [], []
        for flag in (False, True):
            cosim.configure(fmu_parameters(system))
            runs.append(cosim.run(ag, coupling, record=record, limit=limit, compiled=flag))
            # a structure that refused a step is replaced at the next configure
            refusals.append(cosim.structure.failed)
        py, cc = runs
        assert not cc.stable and cc.steps < ag.size
        assert_identical(py, cc)
        assert refusals[0] is refusals[1]
        if coupling == "gauss-seidel":
            assert refusals[1] is refused
    if coupling == "gauss-seidel":
        native = NativeEngine().run(system, record=True, limit=limit)
        assert cc.steps == native.summary["steps"]
        history = np.vstack([cc.history[row] for row in HISTORY_ROWS])
        assert np.array_equal(history, native.history, equal_nan=True)
    cosim.configure(fmu_parameters(make_system(ag[:200] / scale, "linear", Actuator(0.0))))
    assert cosim.run(ag[:200] / scale).stable


def test_a_failing_call_is_reported_like_the_python_loop(cosim, motion):
    system = make_system(motion, "linear", Actuator(0.01))
    bad = motion.copy()
    bad[100] = np.nan
    errors = []
    for flag in (False, True):
        cosim.configure(fmu_parameters(system))
        with pytest.raises(CosimError) as info:
            cosim.run(bad, compiled=flag)
        errors.append(info.value)
    py, cc = errors
    assert cc.fmu == "Structure" and cc.function == "fmi2DoStep"
    assert cc.time == pytest.approx(100 * DT)
    assert (str(cc), cc.fmu, cc.instance, cc.function, cc.time, cc.status) == (
        str(py),
        py.fmu,
        py.instance,
        py.function,
        py.time,
        py.status,
    )
    assert cosim.failed
    # a failed instance is replaced at the next configure, and the loop runs again
    py, cc = both_loops(cosim, fmu_parameters(system), motion, record=True)
    assert_identical(py, cc)


def test_specimen_failure_is_reported_with_its_fmu(cosim):
    params = fmi_ssp.system_parameters(
        Structure(1.0), Specimen("none", yield_displacement=1e-9), Actuator(), 1e-9, "CR", DT
    )
    cosim.configure(params)
    with pytest.raises(CosimError) as info:
        cosim.run(np.full(16, 1e3), compiled=True)
    assert info.value.fmu == "Specimen" and info.value.function == "fmi2DoStep"
    assert "diverged" in str(info.value)


@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_groundmotion_fmu_in_the_compiled_loop(fmu_paths, motion, tmp_path, coupling):
    t = np.arange(motion.size) * DT
    gm = fmus.build_groundmotion_fmu(t, motion, tmp_path, "synthetic")
    params = fmi_ssp.system_parameters(
        Structure(1.0), Specimen("none", yield_displacement=0.01), Actuator(0.006), 0.01, "CR", DT
    )
    with_fmu = CosimSystem(fmu_paths, groundmotion=gm)
    py, cc = both_loops(with_fmu, params, None, coupling, record=True)
    assert cc.steps == motion.size
    assert_identical(py, cc)


def test_threads_run_compiled_loops_without_deadlock(fmu_paths, motion):
    """pythonfmu takes the GIL inside each call the compiled loop (holding it) makes."""
    systems = [make_system(motion, "none", Actuator(0.002 * (k + 1))) for k in range(2)]
    cosims = [CosimSystem(fmu_paths) for _ in systems]
    expected = []
    for cs, system in zip(cosims, systems, strict=True):
        cs.configure(fmu_parameters(system))
        expected.append(cs.run(motion, record=True, compiled=False))
    results: dict[int, object] = {}
    failures: list[BaseException] = []

    def work(k):
        try:
            for _ in range(3):
                cosims[k].configure(fmu_parameters(systems[k]))
                results[k] = cosims[k].run(motion, record=True, compiled=True)
        except BaseException as exc:  # reported below
            failures.append(exc)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
    for th in threads:
        th.start()
    busy = sum(math.sqrt(i) for i in range(200_000))  # Python work meanwhile
    for th in threads:
        th.join(timeout=120)
    assert not any(th.is_alive() for th in threads), "a compiled loop deadlocked"
    assert not failures, failures
    assert busy > 0
    for k in range(2):
        assert_identical(expected[k], results[k])


# --------------------------------------------------------------------------- C FMUs
needs_cc = pytest.mark.skipif(c_fmus.compiler() is None, reason="no C compiler")


@pytest.fixture(scope="module")
def c_cosim(tmp_path_factory):
    if c_fmus.compiler() is None:
        pytest.skip("no C compiler")
    return CosimSystem(c_fmus.build_c_fmus(tmp_path_factory.mktemp("c-fmus")))


@needs_cc
def test_c_fmu_error_status_stops_the_compiled_loop(c_cosim, motion):
    system = make_system(motion, "linear", Actuator(0.003))
    params = c_fmus.c_parameters(system)
    params["actuator"]["packed_2"] = 0.7 * DT  # its step no longer divides the communication step
    c_cosim.configure(params)
    with pytest.raises(CosimError) as info:
        c_cosim.run(motion, compiled=True)
    err = info.value
    assert (err.fmu, err.instance, err.function, err.time) == (
        "Actuator",
        "actuator",
        "fmi2DoStep",
        0.0,
    )
    assert err.status == 3 and "whole multiple" in str(err)


def test_python_fmi_callables_fall_back_to_the_python_loop(fmu_paths, motion):
    """A master whose FMI functions are wrapped in Python runs them (the Python loop)."""
    cosim = CosimSystem(fmu_paths)
    system = make_system(motion, "none", Actuator(0.004))
    cosim.configure(fmu_parameters(system))
    expected = cosim.run(motion, record=True, compiled=False)
    calls = []
    real = cosim.specimen.do_step

    def do_step(*args):
        calls.append(args[1])
        return real(*args)

    cosim.specimen.do_step = do_step
    cosim.configure(fmu_parameters(system))
    out = cosim.run(motion, record=True)  # compiled by default, but cannot be
    assert len(calls) == motion.size - 1
    assert_identical(expected, out)
