"""FMI 3.0 co-simulation user FMUs: the C plant as ServoHydraulic3.fmu, checks, failures."""

from __future__ import annotations

import ctypes
import json
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import edit_fmu, synthetic_motion
from conftest import refused_in_one_line as _refused

from rths.cli import main
from rths.errors import RthsInputError
from rths.fmi import build
from rths.fmi.engine import FmuEngine, fmu_parameters
from rths.fmi.instance import CosimError, FmuInstance
from rths.fmi.master import CosimSystem
from rths.fmi.userfmu import UserFmu
from rths.physics.actuators import Actuator
from rths.simulation.run import Specimen, Structure, prepare

pytestmark = [pytest.mark.fmu, pytest.mark.cc]  # test tiers: tests/conftest.py

DT = 1.0 / 1024.0
SIM = ["simulate", "--motion", "farfield/2/a", "--freq", "2"]


@pytest.fixture(scope="module")
def plants() -> tuple[Path, Path]:
    """The C plant as FMI 2.0 (ServoHydraulic.fmu) and FMI 3.0 (ServoHydraulic3.fmu)."""
    if build.find_c_compiler() is None:
        pytest.skip("no C compiler")
    return build.servohydraulic_fmu(), build.servohydraulic_fmu(fmi_version=3)


def edit_variable(text: str, name: str, old: str, new: str) -> str:
    """Replace ``old`` by ``new`` in the (one-element) FMI 3.0 variable ``name``."""
    pattern = re.compile(rf'<\w+ name="{name}" [^>]*/>', re.S)
    block = pattern.search(text).group(0)
    assert old in block, (name, old)
    return text.replace(block, block.replace(old, new))


def test_fmi3_plant_is_valid_and_has_the_fmi2_plants_variables(plants):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    fmi2, fmi3 = plants
    assert validate_fmu(str(fmi3)) == []
    md2, md3 = read_model_description(str(fmi2)), read_model_description(str(fmi3))
    assert md3.fmiVersion == "3.0" and md3.modelExchange is None and md3.coSimulation
    v3 = {v.name: v for v in md3.modelVariables}
    for v in md2.modelVariables:
        w = v3[v.name]
        assert (w.valueReference, w.causality, w.unit, w.start) == (
            v.valueReference,
            v.causality,
            v.unit,
            v.start,
        )
        assert w.type == "Float64" and not w.dimensions
    assert set(v3) - {v.name for v in md2.modelVariables} == {"stroke", "time"}
    # the binary exports the FMI 3.0 API only
    with zipfile.ZipFile(fmi3) as zf:
        binaries = [n for n in zf.namelist() if n.startswith("binaries/")]
    assert len(binaries) == 1 and binaries[0].endswith("/ServoHydraulic3.so")


def _system(plant: Path, delay: float):
    ag = synthetic_motion(duration=3.0, dt=DT, seed=5, pga_g=0.4)
    structure = Structure(1.3, 0.03, 2.0)
    specimen = Specimen("stiffness-moderate", strength_ratio=3.0)
    engine = FmuEngine(user={"actuator": UserFmu("actuator", plant)})
    prepared = prepare(ag, DT, structure, specimen, engine=engine)
    return prepared, Actuator(delay)


def test_fmi3_plant_through_the_master_equals_the_fmi2_plant_bit_for_bit(plants):
    runs = {}
    for plant in plants:
        prepared, actuator = _system(plant, 0.004)
        # the exact runs bypass the user's actuator: rths's ideal one, the same in both
        first = prepared.run(actuator, record=True)
        other = prepared.run(Actuator(0.009), record=True)
        again = prepared.run(actuator, record=True)  # after fmi3Reset: the same run
        np.testing.assert_array_equal(again[1].history, first[1].history)
        assert again[0] == first[0]
        runs[plant.name] = (first, other)
    (a, ra), (a9, _) = runs["ServoHydraulic.fmu"]
    (b, rb), (b9, _) = runs["ServoHydraulic3.fmu"]
    np.testing.assert_array_equal(rb.history, ra.history)
    assert b == a and b9 == a9
    assert a.max_error_pct > 1.0 and a9.max_error_pct > a.max_error_pct


def _cosim_runs(plant: Path, compiled: bool | None):
    """A Gauss-Seidel run of the C plant as the actuator, straight through CosimSystem."""
    prepared, actuator = _system(plant, 0.0)
    system = prepared.system.with_actuator(Actuator(0.003, "servo-hydraulic"))
    parameters = fmu_parameters(system)
    for name in ("model", "compensation", "compensation_delay"):  # not the C plant's
        del parameters["actuator"][name]
    cosim = CosimSystem({**build.ensure_fmus(), "Actuator": plant})
    cosim.configure(parameters)
    out = cosim.run(system.ground_acceleration, record=True, compiled=compiled)
    plan = cosim._tables(True).compiled  # the step loop's tables: compiled or not
    for inst in cosim.instances:
        inst.free()
    return out, plan


def test_fmi3_runs_in_the_compiled_and_the_python_loop_alike(plants, monkeypatch):
    """The FMI 3.0 shims are C functions (numba cfuncs): the compiled loop calls them."""
    from rths.fmi import compiled

    if compiled.fmi3_shims() is None:
        pytest.skip("no numba")
    ref, _ = _cosim_runs(plants[0], False)
    fast, plan = _cosim_runs(plants[1], True)
    slow, _ = _cosim_runs(plants[1], False)
    assert plan  # the compiled loop ran
    for name in ("displacement", "measured_displacement", "restoring_force"):
        np.testing.assert_array_equal(fast.history[name], ref.history[name])
        np.testing.assert_array_equal(slow.history[name], ref.history[name])
    # without numba (RTHS_PURE_PYTHON): Python wrappers, the Python loop, the same run
    from rths.physics import _kernel

    monkeypatch.setattr(_kernel, "PURE_PYTHON", True)
    pure, plan = _cosim_runs(plants[1], None)
    assert not plan
    np.testing.assert_array_equal(pure.history["restoring_force"], ref.history["restoring_force"])
    assert pure.peak_measured_displacement == ref.peak_measured_displacement


def test_simulate_cli_fmi3_plant_equals_fmi2_plant(plants, capsys):
    base = SIM + ["--delay", "6ms", "--json"]
    out = []
    for plant in plants:
        assert main(base + ["--actuator-fmu", str(plant)]) == 0
        out.append(json.loads(capsys.readouterr().out))
    assert out[0] == out[1] and out[0]["engine"] == "fmu"


# --------------------------------------------------------------------------
# Checks: one line naming the file, the variable and the problem
# --------------------------------------------------------------------------
MM = '<UnitDefinitions>\n    <Unit name="mm"><BaseUnit m="1" factor="0.001"/></Unit>'
BROKEN = {
    "no_output": (
        lambda t: t.replace('name="measured_displacement"', 'name="y"'),
        ["no_output.fmu", "measured_displacement", "missing"],
    ),
    "int_command": (
        lambda t: edit_variable(
            edit_variable(t, "command", "<Float64", "<Int32"), "command", 'start="0.0"', 'start="0"'
        ),
        ["int_command.fmu", "command", "type Int32", "rths needs Float64"],
    ),
    "float32_command": (
        lambda t: edit_variable(t, "command", "<Float64", "<Float32"),
        ["float32_command.fmu", "command", "type Float32", "rths needs Float64"],
    ),
    "mm_command": (
        lambda t: edit_variable(t, "command", 'unit="m"', 'unit="mm"').replace(
            "<UnitDefinitions>", MM
        ),
        ["mm_command.fmu", "command", "'mm'", "0.001 m"],
    ),
    "array_command": (
        lambda t: re.sub(
            r'(<Float64 name="command" [^>]*?)/>', r'\1><Dimension start="2"/></Float64>', t
        ),
        ["array_command.fmu", "command", "array variable", "scalar Float64"],
    ),
    "me_only": (
        lambda t: re.sub(
            r"<CoSimulation[^>]*/>", '<ModelExchange modelIdentifier="ServoHydraulic3"/>', t
        ),
        ["me_only.fmu", "not a co-simulation FMU", "model exchange only"],
    ),
    "se_only": (
        lambda t: re.sub(
            r"<CoSimulation[^>]*/>",
            '<ScheduledExecution modelIdentifier="ServoHydraulic3"/>',
            t,
        ),
        ["se_only.fmu", "not a co-simulation FMU", "scheduled execution only"],
    ),
    # no step_size parameter to set, and a fixed internal step 1 ms that dt is no multiple of
    "internal_step": (
        lambda t: t.replace('name="step_size"', 'name="h"').replace(
            'canHandleVariableCommunicationStepSize="false"',
            'canHandleVariableCommunicationStepSize="false"\n    fixedInternalStepSize="0.001"',
        ),
        ["internal_step.fmu", "dt = 0.000976562 s", "fixedInternalStepSize is 0.001 s"],
    ),
}


@pytest.mark.parametrize("key", sorted(BROKEN))
def test_checks_refuse_a_broken_fmi3_copy_in_one_line(plants, tmp_path, capsys, key):
    edit, parts = BROKEN[key]
    path = edit_fmu(plants[1], tmp_path / f"{key}.fmu", edit)
    _refused(capsys, SIM + ["--actuator-fmu", str(path)], *parts)


def test_fmi3_parameter_values_are_checked_against_their_types(plants, capsys):
    _refused(
        capsys,
        SIM + ["--actuator-fmu", str(plants[1]), "--actuator-fmu-param", "b1=fast"],
        "ServoHydraulic3.fmu",
        "--actuator-fmu-param b1 (Float64): 'fast' is not a number",
    )
    _refused(
        capsys,
        SIM + ["--actuator-fmu", str(plants[1]), "--actuator-fmu-param", "time=1"],
        "--actuator-fmu-param time",
        "not a parameter (causality independent)",
    )
    # the plant as it is passes the checks (rths sets its step_size to dt)
    assert UserFmu("actuator", plants[1]).check(1.5e-3).fmi3


# --------------------------------------------------------------------------
# Failures during a run: FMU, function and time
# --------------------------------------------------------------------------
def test_terminate_simulation_mid_run_names_fmu_function_and_time(plants, capsys):
    """stroke: |measured_displacement| beyond it ends the test (terminateSimulation)."""
    prepared, actuator = _system(plants[0], 0.004)
    _, ref = prepared.run(actuator, record=True)
    xm = ref.history[1]
    stroke = 0.5 * np.max(np.abs(xm))
    first = int(np.argmax(np.abs(xm) > stroke))  # first communication point beyond it
    user = UserFmu("actuator", plants[1], parameters={"stroke": float(stroke)})
    engine = FmuEngine(user={"actuator": user})
    ag = synthetic_motion(duration=3.0, dt=DT, seed=5, pga_g=0.4)
    failing = prepare(
        ag, DT, Structure(1.3, 0.03, 2.0), Specimen("stiffness-moderate", strength_ratio=3.0),
        engine=engine,
    )  # fmt: skip
    with pytest.raises(CosimError) as info:
        failing.run(actuator)
    exc = info.value
    assert exc.function == "fmi3DoStep" and exc.instance == "actuator"
    assert exc.time == pytest.approx((first - 1) * DT, abs=1e-12)
    text = str(exc)
    assert "actuator FMU ServoHydraulic3.fmu" in text and "ended the run" in text
    assert "exceeds the stroke" in text and "terminateSimulation" in text
    # the failed instance is replaced: the next run is the same run, failing at the same time
    with pytest.raises(CosimError) as again:
        failing.run(actuator)
    assert again.value.time == exc.time and str(again.value) == text
    # the CLI: one line, exit 2
    line = _refused(
        capsys,
        SIM + ["--actuator-fmu", str(plants[1]), "--actuator-fmu-param", "stroke=0.0005"],
        "ServoHydraulic3.fmu",
        "fmi3DoStep",
        "exceeds the stroke",
    )
    assert re.search(r"at t = [0-9.]+ s", line)


def test_fmi3_error_status_names_the_function_time_and_message(plants):
    inst = FmuInstance(plants[1], "actuator", "actuator FMU ServoHydraulic3.fmu")
    assert inst.fmi3
    # a parameter the C plant refuses at the end of initialisation
    with pytest.raises(CosimError) as info:
        inst.initialize({"b2": -1.0})
    assert info.value.function == "fmi3ExitInitializationMode"
    assert "b2 must be finite and > 0" in str(info.value)
    inst.initialize({})  # replaced (freed after fmi3Error), usable again
    vrs, n = inst.refs("command")
    value = (ctypes.c_double * 1)(float("nan"))
    assert inst.set_real(inst.component, vrs, n, value) == 0
    status = inst.do_step(inst.component, 0.0, DT, 1)
    assert status == 3
    exc = inst.fail("fmi2DoStep", status, 0.0)  # the loop's names, translated
    assert exc.function == "fmi3DoStep" and exc.time == 0.0
    assert str(exc).startswith("actuator FMU ServoHydraulic3.fmu (instance 'actuator'): ")
    assert "fmi3DoStep returned error at t = 0 s" in str(exc)
    assert "input command is not finite" in str(exc)
    # a communication step that is no multiple of step_size
    inst.initialize({})
    assert inst.do_step(inst.component, 0.0, 1.5 * DT, 1) == 3
    assert "not a whole multiple" in str(inst.fail("fmi2DoStep", 3, 0.0))
    inst.free()


def test_an_unknown_fmi_version_is_refused(plants, tmp_path):
    path = edit_fmu(plants[1], tmp_path / "v4.fmu", lambda t: t.replace('"3.0"', '"4.0"', 1))
    with pytest.raises(RthsInputError, match=r"v4\.fmu: FMI '4\.0' is not supported"):
        UserFmu("actuator", path).check(DT)


def _plant_exporting(plants, tmp_path: Path, names) -> Path:
    """ServoHydraulic3.fmu rebuilt with only the FMI 3.0 functions ``names`` exported."""
    import fmpy

    script = tmp_path / "exports.map"
    script.write_text("{ global: " + "; ".join(names) + "; local: *; };\n", encoding="utf-8")
    library = tmp_path / "ServoHydraulic3.so"
    source = Path(build.__file__).parent / "servohydraulic" / "servohydraulic3.c"
    command = [*build.find_c_compiler(), *build.C_FLAGS, "-I", str(build.fmi2_headers())]
    command += [str(source), "-o", str(library), f"-Wl,--version-script={script}", "-lm"]
    subprocess.run(command, check=True, capture_output=True)
    out = tmp_path / f"only{len(names)}.fmu"
    with zipfile.ZipFile(plants[1]) as zi, zipfile.ZipFile(out, "w") as zo:
        for item in zi.infolist():
            data = zi.read(item.filename)
            if item.filename.startswith("binaries/"):
                data = library.read_bytes()
            zo.writestr(item, data)
    assert fmpy.platform_tuple in str(zipfile.ZipFile(out).namelist())
    return out


def test_a_binary_with_only_the_functions_rths_calls_runs(plants, tmp_path):
    """fmpy alone would ask for every FMI 3.0 function; rths needs only those it calls."""
    from rths.fmi.instance import _FMI3_REQUIRED

    if sys.platform != "linux":
        pytest.skip("a GNU ld version script")
    lean = _plant_exporting(plants, tmp_path, _FMI3_REQUIRED)
    runs = []
    for plant in (plants[1], lean):
        prepared, actuator = _system(plant, 0.004)
        runs.append(prepared.run(actuator, record=True))
    np.testing.assert_array_equal(runs[1][1].history, runs[0][1].history)
    # without a function rths calls: refused when the FMU is loaded, naming it
    short = _plant_exporting(plants, tmp_path, [n for n in _FMI3_REQUIRED if n != "fmi3DoStep"])
    with pytest.raises(CosimError, match=r"only8\.fmu: the FMU's binary has no fmi3DoStep"):
        FmuInstance(short, "actuator", "actuator FMU only8.fmu")


STUDY = """
name = "fmi3"
motions = ["farfield/2/a"]
scales = [0.001, 1.0]
frequencies = [2.0]
presets = ["linear"]
max_delay = "10ms"
search_grid = ["5ms", "10ms"]
rtol = 0.05

[fmus.actuator]
file = "ServoHydraulic3.fmu"
parameters = { stroke = 0.05 }
"""


def test_a_study_flags_the_task_an_fmi3_fmu_ended_and_goes_on(plants, tmp_path):
    import pandas as pd

    (tmp_path / "study.toml").write_text(STUDY, encoding="utf-8")
    (tmp_path / "ServoHydraulic3.fmu").write_bytes(plants[1].read_bytes())
    out = tmp_path / "out"
    argv = ["study", str(tmp_path / "study.toml"), "--out", str(out), "--workers", "1"]
    assert main(argv + ["--no-progress"]) == 1
    df = pd.read_parquet(out / "results.parquet").sort_values("scale")
    assert list(df["status"]) == ["ok", "error"]  # 0.001 x the record stays within the stroke
    message = df["error"].iloc[1]
    assert "ServoHydraulic3.fmu" in message and "fmi3DoStep ended the run at t = " in message
    assert "exceeds the stroke 0.05 m" in message and "terminateSimulation" in message
