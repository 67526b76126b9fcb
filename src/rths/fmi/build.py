"""Build the rths substructures as FMI 2.0 co-simulation FMUs, and export SSP packages.

FMUs
----
``Structure.fmu``, ``Actuator.fmu``, ``Specimen.fmu``
    pythonfmu slaves (sources in :mod:`rths.fmi.slaves`), thin adapters over the
    same per-step kernels as the native engine. See ``docs/fmi.md`` for their
    variables.
``GroundMotion.fmu``
    one motion as a source FMU, built per motion by :func:`build_groundmotion_fmu`.
``ServoHydraulic.fmu``
    the vRTHS benchmark's servo-hydraulic plant written in C (sources in
    ``rths/fmi/servohydraulic/``, compiled against fmpy's FMI 2.0 headers by
    the C compiler found: ``$CC``, ``cc``, ``gcc`` or ``clang``), built beside
    the others on demand by :func:`servohydraulic_fmu` (and by ``rths fmus build``).
``ServoHydraulic3.fmu``
    the same plant as an FMI 3.0 co-simulation FMU (``servohydraulic3.c``,
    ``modelDescription3.xml``; fmpy's FMI 3.0 headers), built beside it by
    ``servohydraulic_fmu(fmi_version=3)`` (and by ``rths fmus build``).

Every FMU bundles its own copy of the kernels as a uniquely named package
(``rths_structure_physics``, ...) laid out like rths itself (``errors.py``,
``physics/boucwen.py``, ... so that the kernels' relative imports resolve
unchanged). The substructures bundle rths's own ``physics/_kernel.py`` (numba
when the host has it, plain Python otherwise), the lane loops their steps run
at L = 1 and the fast-path support modules (:data:`SUBSTRUCTURE_SUPPORT`), and
run on rths's FMI export layer (:func:`bridged`) where it can be compiled;
GroundMotion.fmu has an identity ``_kernel.py``. No FMU needs rths itself,
only a Python with the same ABI as pythonfmu's binary (the one that built them)
in the host process.

Cache
-----
:func:`build_fmus` builds the three substructure FMUs into
``$RTHS_FMU_CACHE/<hash>/`` (default ``~/.cache/rths/fmus/<hash>/``), where
``<hash>`` is a digest of everything that goes into them: the slave scripts,
the bundled kernel files, pythonfmu's version, the Python version and
:data:`BUILD_FORMAT`. Change any of them and the next call builds a new set;
an existing set is reused as is. Builds are atomic (built aside, then
renamed), so concurrent processes never see half an FMU.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np

from ..errors import RthsInputError, writing
from .toolchain import cache_root, find_c_compiler, fmi2_headers

#: Bump when the way FMUs are assembled changes (it enters the cache hash).
#: 2: the kernels moved into ``physics/`` of the bundled package.
#: 3: the substructure FMUs bundle rths's ``_kernel.py``, the lane loops and the
#: fast-path support modules, and run on rths's FMI export layer.
BUILD_FORMAT = 3

#: The substructure FMUs: model name -> slave module (globally unique names).
SUBSTRUCTURES = {
    "Structure": "rths_structure_fmu",
    "Actuator": "rths_actuator_fmu",
    "Specimen": "rths_specimen_fmu",
}
GROUNDMOTION = ("GroundMotion", "rths_groundmotion_fmu")

#: Kernel files copied from the rths package into every FMU, by their path in
#: rths (the same path in the bundled package: the kernels import ``..errors``).
KERNEL_FILES = ("errors.py", "physics/integrators.py", "physics/actuators.py", "physics/boucwen.py")
#: Where the kernel decorator goes in the bundled package.
_KERNEL_MODULE = "physics/_kernel.py"
#: What the substructure FMUs bundle beyond :data:`KERNEL_FILES`: rths's own
#: ``_kernel.py`` (numba when the host has it) and the lane loops, which their
#: steps run at L = 1 (``slaves/single_support.py``).
SUBSTRUCTURE_KERNEL_FILES = (*KERNEL_FILES, "physics/lanes.py", _KERNEL_MODULE)
#: Support modules of the substructure slaves (``slaves/``), bundled beside the kernels.
SUBSTRUCTURE_SUPPORT = (
    "fmi_support.py",
    "buffer_support.py",
    "fast_step_support.py",
    "single_support.py",
    "single_steps.py",
)

#: The ``_kernel.py`` bundled into GroundMotion.fmu: no numba, no JIT at start-up.
IDENTITY_KERNEL = '''"""Kernel decorator of the FMU copy of the rths kernels: the identity.

The FMU runs the kernels as plain Python (standard library only), so it
needs no numba and starts without a JIT compilation.
"""

PURE_PYTHON = True


def kernel(func):
    """Return ``func`` unchanged."""
    return func
'''

#: Model options of each FMU (pythonfmu build options; see docs/fmi.md).
#: needsExecutionTool is false: the FMU contains the model, it only needs a
#: Python runtime in the process (documented), not an external tool.
FMU_OPTIONS = {
    "Structure": {"canHandleVariableCommunicationStepSize": False},
    "Actuator": {"canHandleVariableCommunicationStepSize": False},
    # rate-independent: any step works
    "Specimen": {"canHandleVariableCommunicationStepSize": True},
    "GroundMotion": {"canHandleVariableCommunicationStepSize": False},
}
_COMMON_OPTIONS = {
    "needsExecutionTool": False,
    "canInterpolateInputs": False,
    "canBeInstantiatedOnlyOncePerProcess": False,
    "canGetAndSetFMUstate": False,
    "canSerializeFMUstate": False,
}

_PACKAGE_DIR = Path(__file__).resolve().parents[1]  # the rths package
_SOURCE_DIR = Path(__file__).resolve().parent / "slaves"
_MOTION_CSV = "ground_motion.csv"

#: The C FMU: model identifier and its source files (package data).
SERVOHYDRAULIC = "ServoHydraulic"
_C_DIR = Path(__file__).resolve().parent / "servohydraulic"
_C_SOURCE = "servohydraulic.c"
_C_FILES = (_C_SOURCE, "modelDescription.xml", "servohydraulic3.c", "modelDescription3.xml")
#: The FMI 3.0 plant: model identifier, (source, model description) by FMI version.
SERVOHYDRAULIC3 = "ServoHydraulic3"
_C_BUILDS = {
    2: (SERVOHYDRAULIC, _C_SOURCE, "modelDescription.xml"),
    3: (SERVOHYDRAULIC3, "servohydraulic3.c", "modelDescription3.xml"),
}
#: -ffp-contract=off: no fused multiply-add, so that the C plant repeats the
#: Python kernel's floating-point operations exactly.
C_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off")
NO_COMPILER = (
    "no C compiler found ($CC, cc, gcc or clang): ServoHydraulic.fmu (the C servo-hydraulic "
    "plant) is not built; the Python FMUs are"
)


def physics_package(model: str) -> str:
    """Name of the kernel package bundled into the FMU ``model``."""
    return f"rths_{model.lower()}_physics"


def _slave_sources() -> dict[str, bytes]:
    """Every source file that goes into the FMUs, by a stable name."""
    files = {}
    for module in [*SUBSTRUCTURES.values(), GROUNDMOTION[1]]:
        files[f"slaves/{module}.py"] = (_SOURCE_DIR / f"{module}.py").read_bytes()
    for name in SUBSTRUCTURE_SUPPORT:
        files[f"slaves/{name}"] = (_SOURCE_DIR / name).read_bytes()
    for name in SUBSTRUCTURE_KERNEL_FILES:
        files[f"kernels/{name}"] = (_PACKAGE_DIR / name).read_bytes()
    files["kernels/identity/_kernel.py"] = IDENTITY_KERNEL.encode()
    for name in _C_FILES:
        files[f"c/{name}"] = (_C_DIR / name).read_bytes()
    return files


def sources_digest(tag: str, files: Mapping[str, bytes]) -> str:
    """Digest of an FMU set's ``files`` and build environment (16 hex digits).

    The one cache key of rths's FMU sets (:func:`source_hash`, the lane FMUs'
    :func:`rths.fmi.lanefmus.lanes_source_hash`): ``tag`` (the set's build
    format), pythonfmu's and Python's versions, every file's name and content,
    and the export layer, so that a bridged and a stock set never share a
    directory.
    """
    import pythonfmu  # lazy: pythonfmu (~20 ms) only to hash or build

    digest = hashlib.sha256()
    digest.update(f"{tag};pythonfmu={pythonfmu.__version__};".encode())
    digest.update(f"python={sys.version_info[0]}.{sys.version_info[1]};".encode())
    for name, content in sorted(files.items()):
        digest.update(name.encode() + b"\0" + hashlib.sha256(content).digest())
    digest.update(f"bridge={bridge_key()};".encode())
    return digest.hexdigest()[:16]


def source_hash() -> str:
    """Digest of the FMUs' sources and build environment (16 hex digits)."""
    return sources_digest(f"format={BUILD_FORMAT}", _slave_sources())


def bridge_wanted() -> bool:
    """rths's pythonfmu FMUs run on its FMI export layer unless ``RTHS_FMI_BRIDGE=0``."""
    return os.environ.get("RTHS_FMI_BRIDGE", "1").strip() not in ("0", "no", "off", "false")


def bridge_key() -> str:
    """What of the export layer enters a cache hash: its :func:`~rths.fmi.bridge.bridge_hash`,
    or ``off``."""
    if not bridge_wanted():
        return "off"
    from . import bridge  # lazy: only to hash or build

    return bridge.bridge_hash()


def bridged(path: Path) -> Path:
    """``path`` with its Linux binary replaced by the bridge (:mod:`rths.fmi.bridge`), in place.

    The bridge copies consecutive fmi2SetReal/fmi2GetReal ranges without Python
    (the slaves' ``RealBuffers``) and calls their compiled fmi2DoStep. Where it
    cannot be compiled (no C compiler, not Linux x86-64) or with
    ``RTHS_FMI_BRIDGE=0``, pythonfmu's own binary stays: same results, slower.
    """
    if not bridge_wanted():
        return path
    from . import bridge

    library = bridge.compile_bridge(cache_root() / "bridge")
    if library is None:
        return path
    return bridge.with_bridge(path, path, library)


def _is_fmu_module(name: str) -> bool:
    top = name.split(".", 1)[0]
    return top.startswith("rths_") and (top.endswith("_fmu") or top.endswith("_physics"))


@contextlib.contextmanager
def _isolated_imports() -> Iterator[None]:
    """Build in a clean import state and leave none of the build's modules behind.

    pythonfmu imports the slave script to write its model description, and
    leaves the script's directory on ``sys.path``. An FMU module already
    loaded in this process (from an earlier FMU) would be used instead of the
    sources being built, and the build's modules, from a deleted staging
    directory, would later shadow the FMU's own copies.
    """
    saved_path = list(sys.path)
    stashed = {name: mod for name, mod in sys.modules.items() if _is_fmu_module(name)}
    for name in stashed:
        del sys.modules[name]
    try:
        yield
    finally:
        for name in [n for n in sys.modules if _is_fmu_module(n)]:
            del sys.modules[name]
        sys.modules.update(stashed)
        sys.path[:] = saved_path


def _stage(model: str, module: str, staging: Path) -> tuple[Path, Path]:
    """Copy the slave script and its physics package into ``staging``.

    The substructures get :data:`SUBSTRUCTURE_KERNEL_FILES` and
    :data:`SUBSTRUCTURE_SUPPORT`; GroundMotion the kernels, the identity
    ``_kernel.py`` and ``fmi_support.py``.
    """
    script = staging / f"{module}.py"
    shutil.copy2(_SOURCE_DIR / f"{module}.py", script)
    package = staging / physics_package(model)
    package.mkdir()
    (package / "__init__.py").write_text(
        f'"""The rths physics kernels bundled into {model}.fmu (standard library only)."""\n'
    )
    (package / "physics").mkdir()
    (package / "physics" / "__init__.py").write_text('"""The bundled physics kernels."""\n')
    substructure = model in SUBSTRUCTURES
    for name in SUBSTRUCTURE_KERNEL_FILES if substructure else KERNEL_FILES:
        shutil.copy2(_PACKAGE_DIR / name, package / name)
    if not substructure:
        (package / _KERNEL_MODULE).write_text(IDENTITY_KERNEL)
    for name in SUBSTRUCTURE_SUPPORT if substructure else ("fmi_support.py",):
        shutil.copy2(_SOURCE_DIR / name, package / name)
    return script, package


def _build_one(model: str, module: str, out: Path, extra_files: Mapping[str, str] = {}) -> Path:
    """Build ``model`` into the file ``out``; ``extra_files`` go into its resources."""
    from pythonfmu.builder import FmuBuilder  # lazy: as above

    with tempfile.TemporaryDirectory(prefix=f"rths-{model.lower()}-") as tmp:
        staging = Path(tmp)
        script, package = _stage(model, module, staging)
        project = [package]
        for name, text in extra_files.items():
            path = staging / name
            path.write_text(text, encoding="utf-8")
            project.append(path)
        options = {**_COMMON_OPTIONS, **FMU_OPTIONS[model]}
        with _isolated_imports():
            built = FmuBuilder.build_FMU(
                script, dest=out, project_files=project, **{k: str(v) for k, v in options.items()}
            )
    return Path(built)


def build_fmus(dest: str | os.PathLike | None = None, force: bool = False) -> dict[str, Path]:
    """Build Structure.fmu, Actuator.fmu and Specimen.fmu (cached).

    Parameters
    ----------
    dest : path, optional
        Directory to build into. By default the cache directory
        ``cache_root() / source_hash()``, reused when complete.
    force : bool
        Rebuild even if the FMUs exist.

    Returns
    -------
    dict
        Model name -> path of the ``.fmu`` file.
    """
    if dest is None:
        target = cache_root() / source_hash()
    else:
        target = Path(dest)
    paths = {model: target / f"{model}.fmu" for model in SUBSTRUCTURES}
    if not force and all(p.is_file() for p in paths.values()):
        return paths
    if dest is None:
        # the cache is chosen by the environment, not by the caller: say which
        option = "RTHS_FMU_CACHE"
        if not os.environ.get("RTHS_FMU_CACHE"):
            option = "the FMU cache; set RTHS_FMU_CACHE to a writable directory"
        with writing(cache_root(), option):
            return _build_set(target, paths, dest is None, force)
    return _build_set(target, paths, False, force)


def _build_set(target: Path, paths: dict[str, Path], cached: bool, force: bool) -> dict[str, Path]:
    """Build the substructure FMUs into ``target`` (see :func:`build_fmus`)."""
    target.parent.mkdir(parents=True, exist_ok=True)
    # build aside and rename: another process never sees a partial set
    work = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        for model, module in SUBSTRUCTURES.items():
            bridged(_build_one(model, module, work / f"{model}.fmu"))
        if target.exists():
            if cached and not force and all(p.is_file() for p in paths.values()):
                return paths  # a concurrent build finished first
            for model in SUBSTRUCTURES:
                os.replace(work / f"{model}.fmu", paths[model])
        else:
            try:
                os.rename(work, target)
            except OSError:
                if not all(p.is_file() for p in paths.values()):
                    raise
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return paths


_ENSURED: dict[tuple[Path, bool], dict[str, Path]] = {}


def ensure_fmus() -> dict[str, Path]:
    """The cached FMU set for the current sources, built on first use in this process."""
    key = (cache_root(), bridge_wanted())
    known = _ENSURED.get(key)
    if known is not None and all(p.is_file() for p in known.values()):
        return known
    paths = build_fmus()
    _ENSURED[key] = paths
    return paths


def build_servohydraulic_fmu(out: str | os.PathLike, fmi_version: int = 2) -> Path:
    """Compile the C servo-hydraulic plant into the FMU file ``out``.

    The FMU holds ``modelDescription.xml``, ``binaries/<platform>/ServoHydraulic.<ext>``
    and ``sources/servohydraulic.c`` (so that others can rebuild it). Written
    aside and renamed: never a partial file. ``fmi_version=3``: the FMI 3.0
    FMU, ``binaries/<platform tuple>/ServoHydraulic3.<ext>`` and both sources
    (``servohydraulic3.c`` includes ``servohydraulic.c``).

    Raises
    ------
    RthsInputError
        :data:`NO_COMPILER` where no C compiler exists, or the compiler's error.
    """
    import fmpy  # lazy

    if fmi_version not in _C_BUILDS:
        raise RthsInputError(f"the C plant is built for FMI 2 or 3, not {fmi_version!r}")
    identifier, source, description = _C_BUILDS[fmi_version]
    compiler = find_c_compiler()
    if compiler is None:
        raise RthsInputError(NO_COMPILER)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    platform = fmpy.platform if fmi_version == 2 else fmpy.platform_tuple
    binary = f"binaries/{platform}/{identifier}{fmpy.sharedLibraryExtension}"
    with tempfile.TemporaryDirectory(prefix="rths-servohydraulic-") as tmp:
        library = Path(tmp) / f"{identifier}{fmpy.sharedLibraryExtension}"
        command = [
            *compiler,
            *C_FLAGS,
            "-I",
            str(fmi2_headers()),
            str(_C_DIR / source),
            "-o",
            str(library),
            "-lm",
        ]
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode != 0:
            first = (done.stderr or done.stdout).strip().splitlines()
            raise RthsInputError(
                f"compiling {identifier}.fmu with {compiler[0]} failed: "
                + (first[0] if first else f"exit code {done.returncode}")
            )
        partial = out.with_name(f".{out.name}.{os.getpid()}.tmp")
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as fmu:
            fmu.write(_C_DIR / description, "modelDescription.xml")
            for name in sorted({_C_SOURCE, source}):
                fmu.write(_C_DIR / name, f"sources/{name}")
            fmu.write(library, binary)
        os.replace(partial, out)
    return out


def servohydraulic_fmu(
    dest: str | os.PathLike | None = None, force: bool = False, fmi_version: int = 2
) -> Path:
    """Path of ServoHydraulic.fmu, beside the cached FMU set (built on first use).

    Parameters
    ----------
    dest : path, optional
        Directory to build into instead of the cache (``cache_root() / source_hash()``).
    force : bool
        Rebuild even if it exists.
    fmi_version : {2, 3}
        3: ServoHydraulic3.fmu, the same plant as an FMI 3.0 co-simulation FMU.

    Raises
    ------
    RthsInputError
        Where no C compiler exists (:data:`NO_COMPILER`).
    """
    if dest is None:
        target = cache_root() / source_hash()
    else:
        target = Path(dest)
    if fmi_version not in _C_BUILDS:
        raise RthsInputError(f"the C plant is built for FMI 2 or 3, not {fmi_version!r}")
    path = target / f"{_C_BUILDS[fmi_version][0]}.fmu"
    if path.is_file() and not force:
        return path
    if dest is None:
        with writing(cache_root(), "RTHS_FMU_CACHE"):
            return build_servohydraulic_fmu(path, fmi_version)
    return build_servohydraulic_fmu(path, fmi_version)


def motion_csv(time: np.ndarray, acceleration: np.ndarray, description: str = "") -> str:
    """The CSV text a GroundMotion FMU reads (17 significant digits: exact round trip)."""
    time = np.asarray(time, dtype=np.float64)
    acc = np.asarray(acceleration, dtype=np.float64)
    if time.ndim != 1 or time.shape != acc.shape or time.size < 2:
        raise RthsInputError("a ground motion needs matching time and acceleration arrays (>= 2)")
    if not (np.all(np.isfinite(time)) and np.all(np.isfinite(acc))):
        raise RthsInputError("the ground motion has non-finite values")
    steps = np.diff(time)
    dt = (time[-1] - time[0]) / (time.size - 1)
    if not dt > 0.0 or np.max(np.abs(steps - dt)) > 1e-6 * dt:
        raise RthsInputError("a GroundMotion FMU needs a uniformly sampled, increasing time")
    lines = []
    if description:
        lines.append("# " + " ".join(description.split()))
    lines.append("time [s],ground_acceleration [m/s2]")
    lines += [f"{t!r},{a!r}" for t, a in zip(time.tolist(), acc.tolist(), strict=True)]
    return "\n".join(lines) + "\n"


def build_groundmotion_fmu(
    time: np.ndarray,
    acc_ms2: np.ndarray,
    dest: str | os.PathLike,
    description: str = "",
) -> Path:
    """Build a GroundMotion.fmu that plays one motion.

    Parameters
    ----------
    time : numpy.ndarray
        Uniformly sampled time [s]; the communication step must equal its step.
    acc_ms2 : numpy.ndarray
        Ground acceleration [m/s2].
    dest : path
        A ``.fmu`` file name, or a directory (the file is ``GroundMotion.fmu``).
    description : str
        Name of the motion, written into the FMU's description.
    """
    csv = motion_csv(time, acc_ms2, description)
    dest = Path(dest)
    out = dest if dest.suffix == ".fmu" else dest / "GroundMotion.fmu"
    out.parent.mkdir(parents=True, exist_ok=True)
    return _build_one(GROUNDMOTION[0], GROUNDMOTION[1], out, {_MOTION_CSV: csv})


__all__ = [
    "BUILD_FORMAT",
    "bridge_key",
    "bridge_wanted",
    "bridged",
    "NO_COMPILER",
    "SERVOHYDRAULIC",
    "SERVOHYDRAULIC3",
    "SUBSTRUCTURES",
    "build_fmus",
    "build_groundmotion_fmu",
    "build_servohydraulic_fmu",
    "find_c_compiler",
    "fmi2_headers",
    "servohydraulic_fmu",
    "cache_root",
    "ensure_fmus",
    "motion_csv",
    "physics_package",
    "source_hash",
]
