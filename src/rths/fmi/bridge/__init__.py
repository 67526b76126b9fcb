"""A faster FMI 2.0 export layer for rths's pythonfmu FMUs (the "bridge").

pythonfmu (0.7) ships one C++ binary, ``libpythonfmu-export.so``, copied into
every FMU as ``binaries/linux64/<model identifier>.so``. Its ``fmi2SetReal``
and ``fmi2GetReal`` build a Python list of value references and a list of
values element by element (``Py_BuildValue`` per value, ~70 ns) before
calling the slave's ``set_real(vrs, values)`` / ``get_real(vrs)``: with the
lane FMUs that is the floor of a co-simulation step.

``rths_pyfmu_export.c`` (beside this module) is a drop-in replacement: the
same slave discovery, constructor arguments, statuses, log messages and
FMI 2.0 co-simulation functions as pythonfmu's binary (see the C file's
header), plus two fast paths. When the slave defines
``fmi_real_store()`` (a buffer of doubles by value reference and the ranges
that may be copied directly) the values of consecutive value references are
one ``memcpy`` with no Python call; when it defines
``set_real_buffer(vr_first, n, values)`` / ``get_real_buffer(vr_first, n,
out)`` they pass as a zero-copy memoryview of the caller's array
(:mod:`rths.fmi.slaves.buffer_support`). Any other pythonfmu slave, and any
other range, runs through pythonfmu's list protocol.

- :func:`compile_bridge` compiles the library (system C compiler, Python's
  and fmpy's FMI 2.0 headers), cached by source and Python version; None
  where that is impossible, :func:`unavailable_reason` says why in one line.
- :func:`with_bridge` writes a copy of a pythonfmu FMU with its Linux binary
  replaced by the bridge (everything else byte for byte the same).

Linux only (``binaries/linux64``); the FMU's other binaries stay pythonfmu's.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path

from ...errors import RthsInputError

#: The C source of the bridge (package data).
BRIDGE_SOURCE = Path(__file__).resolve().parent / "rths_pyfmu_export.c"
#: The mixin bundled by ``with_bridge(..., lane_buffers=True)``.
BUFFER_SUPPORT = Path(__file__).resolve().parents[1] / "slaves" / "buffer_support.py"
#: Compiler flags (no -lpython: the host provides the Python C API, as with pythonfmu).
BRIDGE_FLAGS = (
    "-std=c99",
    "-D_POSIX_C_SOURCE=200809L",
    "-O2",
    "-fPIC",
    "-shared",
    "-fvisibility=hidden",
)
_PLATFORM = "linux64"
_reason: str | None = None

#: Appended to a lane FMU's bundled ``lanes_support.py`` by ``lane_buffers=True``.
_RETROFIT = b"""

# added by rths.fmi.bridge.with_bridge(lane_buffers=True): the bridge's fast path
from .buffer_support import RealBuffers as _RealBuffers  # noqa: E402

for _name in ("fmi_real_store", "set_real_buffer", "get_real_buffer", "_store_view"):
    setattr(LaneSlave, _name, getattr(_RealBuffers, _name))
"""


def unavailable_reason() -> str | None:
    """Why the last :func:`compile_bridge` returned None (one line), else None."""
    return _reason


def _fail(reason: str) -> None:
    global _reason
    _reason = reason
    return None


def _python_include() -> Path | None:
    for key in ("include", "platinclude"):
        path = sysconfig.get_paths().get(key)
        if path and (Path(path) / "Python.h").is_file():
            return Path(path)
    return None


def bridge_hash() -> str:
    """Digest of the bridge's source, flags and the Python it is built for (16 hex)."""
    digest = hashlib.sha256()
    digest.update(BRIDGE_SOURCE.read_bytes())
    digest.update(" ".join(BRIDGE_FLAGS).encode())
    digest.update(f"{sys.implementation.cache_tag};{sys.platform}".encode())
    return digest.hexdigest()[:16]


def compile_bridge(out_dir: str | os.PathLike) -> Path | None:
    """Compile the bridge into ``out_dir`` (once: cached by :func:`bridge_hash`).

    Parameters
    ----------
    out_dir : path
        Directory of the library ``rths_pyfmu_export-<hash>.so``.

    Returns
    -------
    Path or None
        The shared library; None where it cannot be built (not Linux x86-64, no
        C compiler, no Python or FMI headers, a compiler error), the reason in
        :func:`unavailable_reason`.
    """
    global _reason
    from ..toolchain import find_c_compiler, fmi2_headers

    if not (sys.platform.startswith("linux") and sys.maxsize > 2**32):
        return _fail(f"the bridge is built for Linux 64-bit only, not {sys.platform}")
    out = Path(out_dir) / f"rths_pyfmu_export-{bridge_hash()}.so"
    if out.is_file():
        _reason = None
        return out
    compiler = find_c_compiler()
    if compiler is None:
        return _fail("no C compiler found ($CC, cc, gcc or clang): the FMI bridge is not built")
    include = _python_include()
    if include is None:
        return _fail("Python's C headers (Python.h) are not installed: the FMI bridge is not built")
    headers = fmi2_headers()
    if not (headers / "fmi2Functions.h").is_file():
        return _fail(f"fmpy's FMI 2.0 headers are missing ({headers}): the FMI bridge is not built")
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    command = [
        *compiler,
        *BRIDGE_FLAGS,
        "-I",
        str(include),
        "-I",
        str(headers),
        str(BRIDGE_SOURCE),
        "-o",
        str(partial),
    ]
    try:
        done = subprocess.run(command, capture_output=True, text=True)
    except OSError as exc:
        return _fail(f"the C compiler {compiler[0]} could not run: {exc}")
    if done.returncode != 0:
        partial.unlink(missing_ok=True)
        lines = (done.stderr or done.stdout).strip().splitlines()
        first = lines[0] if lines else f"exit code {done.returncode}"
        return _fail(f"compiling the FMI bridge with {compiler[0]} failed: {first}")
    os.replace(partial, out)  # never a partial library under the final name
    _reason = None
    return out


def _model_identifier(fmu: zipfile.ZipFile, path: Path) -> str:
    from xml.etree import ElementTree

    try:
        root = ElementTree.fromstring(fmu.read("modelDescription.xml"))
    except (KeyError, ElementTree.ParseError):
        raise RthsInputError(f"{path}: not an FMU (no readable modelDescription.xml)") from None
    cs = root.find("CoSimulation")
    if root.get("fmiVersion") != "2.0" or cs is None or not cs.get("modelIdentifier"):
        raise RthsInputError(f"{path}: not an FMI 2.0 co-simulation FMU")
    return cs.get("modelIdentifier")


def with_bridge(
    fmu_path: str | os.PathLike,
    out_path: str | os.PathLike,
    bridge: str | os.PathLike | None = None,
    lane_buffers: bool = False,
) -> Path:
    """Write a copy of the pythonfmu FMU ``fmu_path`` running on the bridge.

    Parameters
    ----------
    fmu_path : path
        An FMI 2.0 co-simulation FMU built by pythonfmu (``resources/slavemodule.txt``).
    out_path : path
        The copy (written aside and renamed: never a partial file).
    bridge : path, optional
        The compiled bridge; by default :func:`compile_bridge` into the FMU
        cache (``rths.fmi.build.cache_root() / "bridge"``).
    lane_buffers : bool
        Also give a lane FMU built before the lane slaves adopted
        :class:`~rths.fmi.slaves.buffer_support.RealBuffers` the fast-path
        methods: ``buffer_support.py`` is added next to the bundled
        ``lanes_support.py``, which gets three lines attaching them to
        ``LaneSlave`` (``fmi_real_store``, ``set_real_buffer``,
        ``get_real_buffer``). Ignored for other FMUs, or when ``LaneSlave`` already
        defines ``set_real_buffer``.

    Returns
    -------
    Path
        ``out_path``. Its ``binaries/linux64/<model identifier>.so`` is the
        bridge; every other entry is copied unchanged.

    Raises
    ------
    RthsInputError
        ``fmu_path`` is not a pythonfmu FMI 2.0 co-simulation FMU with a Linux
        binary, or the bridge cannot be built (the reason).
    """
    from ..toolchain import cache_root

    source, out = Path(fmu_path), Path(out_path)
    if bridge is None:
        bridge = compile_bridge(cache_root() / "bridge")
        if bridge is None:
            raise RthsInputError(unavailable_reason() or "the FMI bridge is not available")
    library = Path(bridge).read_bytes()
    try:
        fmu = zipfile.ZipFile(source)
    except (OSError, zipfile.BadZipFile) as exc:
        raise RthsInputError(f"{source}: not a readable FMU ({exc})") from None
    with fmu:
        identifier = _model_identifier(fmu, source)
        names = fmu.namelist()
        binary = f"binaries/{_PLATFORM}/{identifier}.so"
        if "resources/slavemodule.txt" not in names:
            raise RthsInputError(f"{source}: not built by pythonfmu (no resources/slavemodule.txt)")
        if binary not in names:
            raise RthsInputError(f"{source}: has no Linux binary {binary}")
        supports = []
        if lane_buffers:
            for name in names:
                if name.startswith("resources/") and name.endswith("/lanes_support.py"):
                    text = fmu.read(name)
                    if b"def set_real_buffer" not in text and b"RealBuffers" not in text:
                        supports.append(name)
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, partial = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
        os.close(fd)
        try:
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as copy:
                for info in fmu.infolist():
                    data = library if info.filename == binary else fmu.read(info)
                    if info.filename in supports:
                        data += _RETROFIT
                    copy.writestr(info, data, compress_type=zipfile.ZIP_DEFLATED)
                for name in supports:
                    copy.writestr(
                        name.rsplit("/", 1)[0] + "/buffer_support.py", BUFFER_SUPPORT.read_bytes()
                    )
            os.replace(partial, out)
        except BaseException:
            Path(partial).unlink(missing_ok=True)
            raise
    return out


__all__ = [
    "BRIDGE_SOURCE",
    "bridge_hash",
    "compile_bridge",
    "unavailable_reason",
    "with_bridge",
]
