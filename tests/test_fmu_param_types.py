"""Users' FMU parameters of every FMI type (Real, Integer, Boolean, Enumeration, String;
FMI 3.0's Float32/64, Int8 ... UInt64): read, refused in one line, and set in a run.

The FMUs are TypedParams.fmu (FMI 2.0) and TypedParams3.fmu (FMI 3.0), compiled
here from tests/data/typedparams/: an ideal actuator whose output is the command
times a gain that every parameter multiplies (see typedparams.c), so a run's
measured displacement shows that each value arrived.
"""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import refused_in_one_line as _refused

from rths.batch.study import load_study
from rths.errors import RthsInputError
from rths.fmi import build
from rths.fmi.engine import FmuEngine
from rths.fmi.userfmu import UserFmu
from rths.fmi.values import FLOAT32_MAX, TYPES, ValueRefused, parse
from rths.physics.actuators import Actuator
from rths.simulation.run import Specimen, Structure, prepare

DT = 1.0 / 1024.0
SOURCES = Path(__file__).resolve().parent / "data" / "typedparams"
# (modelIdentifier, model description, extra compiler flags) by FMI version
BUILDS = {
    2: ("TypedParams", "modelDescription.xml", []),
    3: ("TypedParams3", "modelDescription3.xml", ["-DTYPED_FMI3"]),
}
MODES = {"unit": 1.0, "half": 0.5, "double": 2.0}  # the FMU's Mode items' factors


def build_typed_fmu(out: Path, version: int) -> Path:
    """Compile typedparams.c into TypedParams.fmu (FMI 2.0) or TypedParams3.fmu (FMI 3.0)."""
    import fmpy

    identifier, description, flags = BUILDS[version]
    library = out / f"{identifier}{fmpy.sharedLibraryExtension}"
    command = [*build.find_c_compiler(), *build.C_FLAGS, *flags, "-I", str(build.fmi2_headers())]
    command += [str(SOURCES / "typedparams.c"), "-o", str(library)]
    subprocess.run(command, check=True, capture_output=True, text=True)
    platform = fmpy.platform if version == 2 else fmpy.platform_tuple
    fmu = out / f"{identifier}.fmu"
    with zipfile.ZipFile(fmu, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(SOURCES / description, "modelDescription.xml")
        z.write(library, f"binaries/{platform}/{library.name}")
    return fmu


@pytest.fixture(scope="module")
def typed(tmp_path_factory) -> dict[int, Path]:
    """{2: TypedParams.fmu, 3: TypedParams3.fmu}, compiled for this module."""
    if build.find_c_compiler() is None:
        pytest.skip("no C compiler ($CC, cc, gcc or clang) to build the typed-parameter FMUs")
    out = tmp_path_factory.mktemp("typed-fmus")
    return {version: build_typed_fmu(out, version) for version in BUILDS}


def test_the_typed_fmus_are_valid(typed):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    for fmu in typed.values():
        assert validate_fmu(str(fmu)) == []
    types3 = {v.type for v in read_model_description(str(typed[3])).modelVariables}
    # every FMI 3.0 type of the table is declared by the FMI 3.0 FMU
    assert {name for name, t in TYPES.items() if t.setter3} <= types3


# --------------------------------------------------------------------------
# The parsers, one type at a time
# --------------------------------------------------------------------------
MODE = SimpleNamespace(
    items=[SimpleNamespace(name=n, value=str(k)) for k, n in enumerate(MODES, 1)]
)


def _var(type_name: str) -> SimpleNamespace:
    return SimpleNamespace(
        type=type_name, declaredType=MODE if type_name == "Enumeration" else None
    )


def _parse(type_name: str, value, fmi3: bool | None = None):
    if fmi3 is None:  # the version that has the type
        fmi3 = TYPES[type_name].setter2 is None
    return parse(value, _var(type_name), fmi3)


@pytest.mark.parametrize("bits, signed", [(b, s) for b in (8, 16, 32, 64) for s in (True, False)])
def test_integer_types_take_their_whole_range_and_nothing_else(bits, signed):
    name = f"{'' if signed else 'U'}Int{bits}"
    lo, hi = (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1) if signed else (0, 2**bits - 1)
    for value in (lo, hi, str(lo), f" {hi} ", "+7" if hi >= 7 else None):
        if value is not None:
            assert _parse(name, value) == int(str(value).strip())
    for value in (lo - 1, hi + 1, str(lo - 1), str(hi + 1)):
        with pytest.raises(ValueRefused, match="out of range"):
            _parse(name, value)
    for value in ("3.5", "3.0", 3.0, "1e3", "0x10", "", "seven", True):
        with pytest.raises(ValueRefused, match="not an integer"):
            _parse(name, value)


def test_fmi2_integer_is_32_bits():
    assert _parse("Integer", "-2147483648", fmi3=False) == -(2**31)
    with pytest.raises(ValueRefused, match="out of range"):
        _parse("Integer", str(2**31), fmi3=False)


def test_reals_floats_booleans_enumerations_strings():
    for name in ("Real", "Float64", "Float32"):
        assert _parse(name, "-2e-3") == -0.002 and _parse(name, 3) == 3.0
        for bad in ("nan", "inf", "fast", "", True, float("nan")):
            with pytest.raises(ValueRefused, match="number"):
                _parse(name, bad)
    assert _parse("Float64", "1e39") == 1e39
    assert _parse("Float32", FLOAT32_MAX) == FLOAT32_MAX
    with pytest.raises(ValueRefused, match="Float32 range"):
        _parse("Float32", "1e39")
    for value, expected in (("true", True), ("FALSE", False), ("1", True), ("0", False)):
        assert _parse("Boolean", value, False) is expected
    for value in (True, False, 1, 0):
        assert _parse("Boolean", value, True) is bool(value)
    for bad in ("maybe", "2", "yes", 2, 1.0, ""):
        with pytest.raises(ValueRefused, match="not a Boolean"):
            _parse("Boolean", bad, False)
    for fmi3 in (False, True):
        assert [_parse("Enumeration", n, fmi3) for n in MODES] == [1, 2, 3]
        assert _parse("Enumeration", "3", fmi3) == 3 and _parse("Enumeration", 2, fmi3) == 2
        with pytest.raises(ValueRefused, match="not one of its items .unit=1, half=2"):
            _parse("Enumeration", "fast", fmi3)
        for bad in ("4", 0, "-1"):
            with pytest.raises(ValueRefused, match="not the number of one of its items"):
                _parse("Enumeration", bad, fmi3)
    assert (
        _parse("String", "a b/c.txt", False) == "a b/c.txt" and _parse("String", "3", True) == "3"
    )
    for bad in (3, 1.5, True):
        with pytest.raises(ValueRefused, match="not a string"):
            _parse("String", bad, False)


def test_types_of_the_other_version_or_unsettable_are_refused():
    for name, fmi3 in (("Real", True), ("Integer", True), ("Float64", False), ("Int8", False)):
        with pytest.raises(ValueRefused, match=f"rths does not set {name} parameters"):
            _parse(name, "1", fmi3)
    for name in ("Binary", "Clock"):
        with pytest.raises(ValueRefused, match=f"rths does not set {name}"):
            _parse(name, "1", True)


# --------------------------------------------------------------------------
# Each type set in a run: measured displacement = gain * command
# --------------------------------------------------------------------------
# (FMU parameter, value as written, the gain it gives; every other parameter leaves it 1)
COMMON = [
    ("scale", "0.75", 0.75),
    ("i32", "3", 3.0),
    ("i32", "-2", -2.0),
    ("flip", "true", -1.0),
    ("flip", "0", 1.0),
    ("mode", "double", 2.0),
    ("mode", "2", 0.5),
    ("label", "abc", 3.0),  # the gain is multiplied by the string's length
]
FMI3_ONLY = [
    ("f32", "0.1", float(np.float32(0.1))),  # the FMU holds the Float32 nearest to 0.1
    ("i8", "-2", -2.0),
    ("u8", "200", 200.0),
    ("i16", "-3", -3.0),
    ("u16", "300", 300.0),
    ("u32", "40", 40.0),
    ("i64", "-5", -5.0),
    ("u64", "7", 7.0),
]
RUNS = [(2, *case) for case in COMMON] + [(3, *case) for case in COMMON + FMI3_ONLY]


@pytest.fixture(scope="module")
def ground() -> np.ndarray:
    """0.5 s of a 2 Hz sine, 0.3 g (a run of the loop, not an earthquake)."""
    t = np.arange(0.0, 0.5, DT)
    return 0.3 * 9.80665 * np.sin(2 * np.pi * 2.0 * t)


def _run(fmu: Path, parameters: dict, ag: np.ndarray):
    user = UserFmu("actuator", fmu, parameters=parameters)
    prepared = prepare(
        ag, DT, Structure(2.0), Specimen("linear"), engine=FmuEngine(user={"actuator": user})
    )
    _, raw = prepared.run(Actuator(0.0), record=True)
    history = prepared.history_table(raw)
    return history["displacement"], history["measured_displacement"]


@pytest.mark.parametrize("version, name, text, gain", RUNS)
def test_each_type_takes_effect_in_a_run(typed, ground, version, name, text, gain):
    command, measured = _run(typed[version], {name: text}, ground)
    assert np.count_nonzero(command) > command.size // 2  # the loop moved
    # the FMU multiplies by the same double: equal by construction
    np.testing.assert_array_equal(measured, gain * command)


def test_study_toml_values_are_read_as_the_cli_text(typed, ground):
    """TOML's int, bool, float and str give the same values (and runs) as the CLI's text."""
    toml = {"i32": 3, "flip": True, "mode": "half", "scale": 2, "label": "ab"}
    text = {"i32": "3", "flip": "1", "mode": "2", "scale": "2.0", "label": "ab"}
    a, b = (UserFmu("actuator", typed[2], parameters=p) for p in (toml, text))
    assert (
        a.parameters
        == b.parameters
        == (("flip", True), ("i32", 3), ("label", "ab"), ("mode", 2), ("scale", 2.0))
    )
    assert a.inputs() == b.inputs()  # the same task id
    command, measured = _run(typed[2], toml, ground)
    np.testing.assert_array_equal(measured, (2.0 * 3 * -1 * 0.5 * 2) * command)


def test_real_and_string_parameters_keep_their_task_values(typed):
    """Real and String values are hashed as the float and str they always were, so the
    task ids of studies with Real (and String) parameters do not change."""
    for version in (2, 3):
        u = UserFmu("actuator", typed[version], parameters={"scale": "0.002", "label": "ab"})
        assert u.inputs()["parameters"] == {"scale": 0.002, "label": "ab"}
        assert UserFmu("actuator", typed[version], parameters={"scale": 0}).parameters == (
            ("scale", 0.0),
        )


# --------------------------------------------------------------------------
# Bad values: one line naming the FMU, the parameter, its type and the value; exit 2
# --------------------------------------------------------------------------
BAD = [
    (2, "i32", "3.5", "(Integer): '3.5' is not an integer"),
    (2, "i32", "2147483648", "(Integer): '2147483648' is out of range"),
    (2, "flip", "maybe", "(Boolean): 'maybe' is not a Boolean"),
    (2, "mode", "fast", "(Enumeration): 'fast' is not one of its items"),
    (2, "mode", "7", "(Enumeration): '7' is not the number of one of its items"),
    (2, "scale", "fast", "(Real): 'fast' is not a number"),
    (3, "i8", "200", "(Int8): '200' is out of range (-128 to 127)"),
    (3, "u8", "-1", "(UInt8): '-1' is out of range (0 to 255)"),
    (3, "u64", str(2**64), f"(UInt64): '{2**64}' is out of range"),
    (3, "i64", "1.5", "(Int64): '1.5' is not an integer"),
    (3, "f32", "1e39", "(Float32): '1e39' is out of the Float32 range"),
    (3, "scale", "nan", "(Float64): 'nan' is not a finite number"),
    (3, "flip", "yes", "(Boolean): 'yes' is not a Boolean"),
    (3, "mode", "quarter", "(Enumeration): 'quarter' is not one of its items"),
]
SIM = ["simulate", "--motion", "farfield/2/a", "--freq", "2"]


@pytest.mark.parametrize("version, name, text, part", BAD)
def test_bad_values_are_refused_in_one_line(typed, capsys, version, name, text, part):
    fmu = typed[version]
    argv = SIM + ["--actuator-fmu", str(fmu), "--actuator-fmu-param", f"{name}={text}"]
    _refused(capsys, argv, f"actuator FMU {fmu.name}", f"--actuator-fmu-param {name} {part}")


STUDY = """
name = "typed"
motions = ["farfield/2/a"]
frequencies = [2.0]
presets = ["linear"]

[fmus.actuator]
file = "{file}"

[fmus.actuator.parameters]
{parameters}
"""


@pytest.mark.parametrize(
    "parameters, part",
    [
        ("i32 = 3.5", "(Integer): 3.5 is not an integer"),
        ("flip = 2", "(Boolean): 2 is not a Boolean"),
        ('mode = "fast"', "(Enumeration): 'fast' is not one of its items"),
        ("label = 7", "(String): 7 is not a string"),
        ("scale = true", "(Real): True is not a number"),
    ],
)
def test_a_study_file_refuses_bad_values_in_one_line(typed, tmp_path, capsys, parameters, part):
    study = tmp_path / "typed.toml"
    study.write_text(STUDY.format(file=typed[2].as_posix(), parameters=parameters))
    with pytest.raises(RthsInputError, match="fmus.actuator") as info:
        load_study(study)
    assert part in str(info.value) and "\n" not in str(info.value)
    argv = ["study", str(study), "--out", str(tmp_path / "out"), "--dry-run"]
    _refused(capsys, argv, "fmus.actuator", "TypedParams.fmu", part)


def test_a_study_file_sets_typed_values(typed, tmp_path):
    study = tmp_path / "typed.toml"
    study.write_text(
        STUDY.format(file=typed[3].as_posix(), parameters='i8 = -3\nflip = true\nmode = "half"')
    )
    (task, *_) = load_study(study).tasks()
    (fmu,) = task.fmus
    assert fmu.parameters == (("flip", True), ("i8", -3), ("mode", 2))
    assert task.inputs()["fmus"]["actuator"]["parameters"] == {"flip": True, "i8": -3, "mode": 2}


# --------------------------------------------------------------------------
# The typed values travel: worker processes, the exact run, an SSP package
# --------------------------------------------------------------------------
def test_typed_values_survive_pickling_and_the_exact_run(typed):
    import pickle

    u = UserFmu(
        "actuator",
        typed[3],
        parameters={"i8": "-3", "flip": "true"},
        exact_parameters={"flip": "0", "mode": "double"},
    )
    assert u.exact_parameters == (("flip", False), ("mode", 3))
    back = pickle.loads(pickle.dumps(u))  # what a worker process gets
    assert back.parameters == u.parameters and back.inputs() == u.inputs()
    assert u.for_exact_run().parameters == (("flip", False), ("i8", -3), ("mode", 3))
    with pytest.raises(RthsInputError, match=r"mode \(Enumeration\): 'triple' is not one"):
        UserFmu("actuator", typed[3], exact_parameters={"mode": "triple"})


def test_an_ssp_package_keeps_each_type(typed):
    from xml.etree import ElementTree

    from rths.fmi import ssp

    u = UserFmu(
        "actuator", typed[2], parameters={"i32": "3", "flip": "1", "mode": "half", "scale": "0.5"}
    )
    xml = ssp.system_structure_xml(
        {"actuator": dict(u.parameters)}, DT, 1.0, user_fmus={"actuator": u}
    )
    found = {}
    for par in ElementTree.fromstring(xml).iter(
        "{http://ssp-standard.org/SSP1/SystemStructureParameterValues}Parameter"
    ):
        (value,) = list(par)
        found[par.get("name")] = (value.tag.rsplit("}", 1)[1], value.get("value"))
    assert found == {
        "flip": ("Boolean", "true"),
        "i32": ("Integer", "3"),
        "mode": ("Enumeration", "half"),
        "scale": ("Real", "0.5"),
    }


def test_cli_values_take_effect(typed, ground, tmp_path, capsys):
    """Through ``rths simulate``: the options' text reaches the FMU (FMI 3.0: Int8 and an item)."""
    from rths.cli import main

    motion = tmp_path / "sine.txt"  # time [s], acceleration [g]
    np.savetxt(motion, np.c_[np.arange(ground.size) * DT, ground / 9.80665])
    history = tmp_path / "h.csv"
    argv = ["simulate", "--motion", str(motion), "--freq", "2", "--preset", "linear"]
    argv += ["--actuator-fmu", str(typed[3]), "--history", str(history)]
    argv += ["--actuator-fmu-param", "i8=-3", "--actuator-fmu-param", "mode=half"]
    assert main(argv) == 0
    capsys.readouterr()
    h = np.genfromtxt(history, delimiter=",", names=True)
    assert np.count_nonzero(h["displacement"]) > h.size // 2
    # the CSV holds 10 significant digits: measured rel. difference <= 6.7e-10, bound 150x
    np.testing.assert_allclose(
        h["measured_displacement"], -1.5 * h["displacement"], rtol=1e-7, atol=0
    )
