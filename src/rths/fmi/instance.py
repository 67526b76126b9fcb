"""One FMU instance over fmpy's low-level FMI 2.0 (or FMI 3.0 co-simulation) API.

Each FMU file is extracted once per process (:func:`extract_fmu`) and
instantiated once (:class:`FmuInstance`); every instance logs into its own
sink through one C callback, and pythonfmu's process-wide interpreter state
is released at exit before the C exit handlers run
(:func:`_release_pythonfmu_states`).

Errors
------
A failing FMI call raises :class:`CosimError` naming the FMU, the instance,
the function and the simulation time, with the messages the FMU logged;
invalid parameters, rejected by an FMU at initialisation, raise
:class:`CosimInputError` (also a :class:`rths.errors.RthsInputError`). An
instance that failed is replaced before the next run, never reused (after
fmi2Error/fmi2Fatal it is abandoned, not freed: see :meth:`FmuInstance.free`).

FMI 3.0
-------
An FMI 3.0 co-simulation FMU is driven through fmpy's :class:`FMU3Slave`
(no event mode, no early return). Its instance offers the FMI 2.0 call
signatures the master's loops use (``set_real``, ``get_real``, ``do_step``)
over ``fmi3SetFloat64``, ``fmi3GetFloat64`` and ``fmi3DoStep``: numba
cfuncs (:func:`rths.fmi.compiled.fmi3_shims`, so the compiled loop runs it
too), or small Python functions without numba. A step that sets
``terminateSimulation`` or ``earlyReturn`` returns :data:`STEP_ENDED` (+1)
and fails like an error status. Errors name the FMI 3.0 function.
"""

from __future__ import annotations

import ast
import atexit
import collections
import ctypes
import itertools
import os
import re
import shutil
import sys
import tempfile
from collections.abc import Mapping, Sequence
from functools import lru_cache
from pathlib import Path

from ..errors import RthsInputError
from . import values as fmi_values
from .status import ENDED_BY as _ENDED_BY
from .status import STATUS as _STATUS
from .status import STEP_ENDED

#: The loop's FMI 2.0 function names, as an FMI 3.0 instance's errors name them.
_FMI3_NAMES = (
    ("fmi2SetReal", "fmi3SetFloat64"),
    ("fmi2GetReal", "fmi3GetFloat64"),
    ("fmi2DoStep", "fmi3DoStep"),
)


class CosimError(RuntimeError):
    """An FMI call failed.

    Attributes
    ----------
    fmu : str or None
        Model name of the FMU (``Structure``, ...).
    instance : str or None
        Instance name in the master (``structure``, ...).
    function : str or None
        The FMI function that failed.
    time : float or None
        Simulation time of the failure [s].
    status : int or None
        The FMI status returned.
    messages : list of str
        What the FMU logged.
    """

    def __init__(
        self,
        message: str,
        fmu: str | None = None,
        instance: str | None = None,
        function: str | None = None,
        time: float | None = None,
        status: int | None = None,
        messages: Sequence[str] = (),
    ):
        super().__init__(message)
        self.fmu = fmu
        self.instance = instance
        self.function = function
        self.time = time
        self.status = status
        self.messages = list(messages)


class CosimInputError(CosimError, RthsInputError):
    """An FMU rejected its parameters (or the master its input): bad user input."""


# ----------------------------------------------------------------------------- logging
# One C logger for every instance, dispatching on componentEnvironment: fmpy's
# variadic proxy keeps a single global Python logger, so it is not used
# (pythonfmu passes the message as the format string, without arguments).
_SINKS: dict[int, collections.deque] = {}
_ENV_IDS = itertools.count(1)


def _log_message(env, instance, status, category, message):
    sink = _SINKS.get(env or 0)
    text = message.decode("utf-8", "replace").replace("%%", "%") if message else ""
    if sink is not None:
        sink.append((int(status), text))


@lru_cache(maxsize=1)
def _c_functions():
    """The C callables every instance's callbacks point to (created once, kept alive)."""
    # lazy: fmpy (~50 ms) only once an FMU is loaded
    from fmpy import calloc, free
    from fmpy.fmi2 import (
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackLoggerTYPE,
        fmi2StepFinishedTYPE,
    )

    return (
        fmi2CallbackLoggerTYPE(_log_message),
        fmi2CallbackAllocateMemoryTYPE(calloc),
        fmi2CallbackFreeMemoryTYPE(free),
        fmi2StepFinishedTYPE(),
    )


def _log_message3(env, status, category, message):
    # FMI 3.0: the message is text, not a format string
    sink = _SINKS.get(env or 0)
    if sink is not None:
        sink.append((int(status), message.decode("utf-8", "replace") if message else ""))


@lru_cache(maxsize=1)
def _c_functions3():
    """The FMI 3.0 callbacks every FMI 3.0 instance points to (created once, kept alive)."""
    from fmpy.fmi3 import fmi3IntermediateUpdateCallback, fmi3LogMessageCallback

    return fmi3LogMessageCallback(_log_message3), fmi3IntermediateUpdateCallback()


def _new_sink() -> tuple[int, collections.deque]:
    env = next(_ENV_IDS)
    sink = collections.deque(maxlen=64)
    _SINKS[env] = sink
    return env, sink


def _make_callbacks():
    """fmi2CallbackFunctions of one instance, and the sink its log messages go to."""
    from fmpy.fmi2 import fmi2CallbackFunctions  # lazy: as above

    logger, alloc, free, step_finished = _c_functions()
    env, sink = _new_sink()
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = logger
    callbacks.allocateMemory = alloc
    callbacks.freeMemory = free
    callbacks.stepFinished = step_finished
    callbacks.componentEnvironment = env
    return callbacks, sink


# ----------------------------------------------------------------------------- fmpy
def import_fmpy():
    """Import fmpy (once per process) without its ``ldconfig -p`` subprocess.

    fmpy's ``__init__`` binds calloc/realloc/free from
    ``CDLL(ctypes.util.find_library("c"))``, and on Linux ``find_library``
    runs ``/sbin/ldconfig -p`` and parses its whole output: a fork and exec in
    every process that loads an FMU (5-60 ms, more than the FMUs' own load).
    For that import only, ``find_library("c")`` answers None on Linux, so
    fmpy's ``CDLL(None)`` is the process's own symbol table, whose calloc and
    free are those of the C library the process (and every FMU in it) runs on.
    Every other name, platform and later call goes to ``find_library`` itself.
    """
    if "fmpy" in sys.modules:
        return sys.modules["fmpy"]
    import ctypes.util

    real = ctypes.util.find_library

    def find_library(name: str) -> str | None:
        if name == "c" and sys.platform.startswith("linux"):
            return None
        return real(name)

    ctypes.util.find_library = find_library
    try:
        import fmpy
    finally:
        ctypes.util.find_library = real
    return fmpy


# ----------------------------------------------------------------------------- extraction
_EXTRACTED: dict[tuple, str] = {}
_EXTRACT_ROOTS: list[tuple[str, int]] = []  # (directory, owning process id)


def _cleanup_extracted() -> None:
    pid = os.getpid()
    for root, owner in _EXTRACT_ROOTS:
        if owner == pid:
            shutil.rmtree(root, ignore_errors=True)


def _root_dir() -> str:
    """This process's directory of extracted FMUs (removed at exit)."""
    pid = os.getpid()
    for root, owner in _EXTRACT_ROOTS:
        if owner == pid:
            return root
    root = tempfile.mkdtemp(prefix="rths-fmus-")
    if not _EXTRACT_ROOTS:
        atexit.register(_cleanup_extracted)
    _EXTRACT_ROOTS.append((root, pid))
    return root


def _shared_extraction(path: Path, st: os.stat_result) -> Path | None:
    """Where an FMU of rths's own cache is extracted once for every process, else None.

    rths's FMUs (in :func:`rths.fmi.build.cache_root`) bundle numba kernels with an
    on-disk cache next to their sources: extracted to a fresh directory in every
    process, each process would compile them again (seconds per FMU set, paid by
    every lane worker process of a study); extracted once, to a directory named
    after the file's version, the second process loads them compiled. Other FMUs
    (users') are extracted per process, as nothing may be written next to them.
    """
    from .build import cache_root  # lazy: build imports much more

    try:
        root = cache_root().resolve()
        path.relative_to(root)
    except (OSError, ValueError):
        return None
    import hashlib

    version = hashlib.sha256(f"{path}|{st.st_mtime_ns}|{st.st_size}".encode()).hexdigest()[:16]
    return root / "extracted" / f"{path.stem}-{version}"


def extract_fmu(path: str | os.PathLike) -> str:
    """Extract an FMU once per process (per file version); returns the directory.

    FMUs of rths's cache are extracted once for all processes
    (:func:`_shared_extraction`); if that directory cannot be written, per process.
    """
    fmpy = import_fmpy()  # lazy: as above

    path = Path(path).resolve()
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size, os.getpid())
    found = _EXTRACTED.get(key)
    if found is not None and os.path.isdir(found):
        return found
    shared = _shared_extraction(path, st)
    if shared is not None:
        try:
            if not shared.is_dir():
                # extracted aside and renamed: another process never sees half of it
                shared.parent.mkdir(parents=True, exist_ok=True)
                aside = tempfile.mkdtemp(prefix=shared.name + ".tmp-", dir=shared.parent)
                fmpy.extract(str(path), unzipdir=aside)
                try:
                    os.replace(aside, shared)
                except OSError:  # another process renamed its copy first
                    shutil.rmtree(aside, ignore_errors=True)
            if shared.is_dir():
                _EXTRACTED[key] = str(shared)
                return str(shared)
        except OSError:
            pass  # an unwritable cache: extract for this process only
    target = tempfile.mkdtemp(prefix=path.stem + "-", dir=_root_dir())
    fmpy.extract(str(path), unzipdir=target)
    _EXTRACTED[key] = target
    return target


# ----------------------------------------------------------------------------- one FMU
#: Instances abandoned after fmi2Error/fmi2Fatal (see FmuInstance.free), kept
#: referenced with their callbacks so that nothing they point to is freed.
_ABANDONED: list = []


# ------------------------------------------------------------------- pythonfmu at exit
def _release_pythonfmu_states() -> int:
    """Drop pythonfmu's process-wide interpreter state before the C exit handlers run.

    Every pythonfmu 0.7 binary keeps a static ``std::shared_ptr<PyState>`` and
    also resets it from an ``__attribute__((destructor))`` function
    (``finalizePythonInterpreter``). At process exit the C++ static destructor
    frees the ``PyState`` first; the library destructor then assigns to the
    destroyed pointer and writes into the freed block (valgrind: "Invalid read
    ... inside a block free'd" in ``finalizePythonInterpreter``). The damage
    surfaces later, at random, as glibc's "corrupted double-linked list" abort
    while other libraries (libgfortran) close, after the program's work is done.

    Calling the exported ``finalizePythonInterpreter`` once, from Python's
    atexit (which runs before the C exit handlers), empties the pointer, so
    both exit-time resets become no-ops. Instances still alive keep their own
    reference to the state. Every loaded library exporting the function (also
    those a different master, such as libcosim, loaded) is found through
    ``/proc/self/maps`` (Linux; elsewhere nothing is done).

    Returns
    -------
    int
        The number of pythonfmu libraries released.
    """
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError:
        return 0
    paths = []
    for line in lines:
        parts = line.split(None, 5)
        if len(parts) == 6 and ".so" in parts[5]:
            path = parts[5].removesuffix(" (deleted)")
            if path not in paths:
                paths.append(path)
    released = 0
    for path in paths:
        try:  # only a library already loaded: RTLD_NOLOAD never maps a new one
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
            release = lib.finalizePythonInterpreter
            lib.fmi2Instantiate  # noqa: B018 - only FMU binaries of pythonfmu
        except (OSError, AttributeError):
            continue
        release.restype = None
        release.argtypes = []
        release()
        released += 1
    return released


atexit.register(_release_pythonfmu_states)
_U32 = ctypes.c_uint
_F64 = ctypes.c_double
_SIZE = ctypes.c_size_t
_FATAL_RE = re.compile(r"(\w+)\((.*)\)\s*$", re.S)


def _clean_message(text: str) -> tuple[str, str | None]:
    """Strip pythonfmu's wrapping of an exception; returns (message, exception class)."""
    if text.startswith("Fatal py exception encountered:"):
        last = text.split("\n", 1)[-1].strip()
        m = _FATAL_RE.match(last)
        if m:
            try:
                inner = ast.literal_eval(m.group(2))
            except (ValueError, SyntaxError):
                inner = m.group(2)
            if isinstance(inner, tuple):
                inner = " ".join(str(x) for x in inner)
            return str(inner), m.group(1)
        return last, None
    return text, None


#: FMI 3.0 functions rths calls; the others need not be in the binary.
_FMI3_REQUIRED = (
    "fmi3InstantiateCoSimulation",
    "fmi3FreeInstance",
    "fmi3EnterInitializationMode",
    "fmi3ExitInitializationMode",
    "fmi3Reset",
    "fmi3SetFloat64",
    "fmi3GetFloat64",
    "fmi3SetString",
    "fmi3DoStep",
)


def _fmu3_slave(**kwargs):
    """fmpy's :class:`FMU3Slave`, tolerant of a binary without the functions rths
    never calls (fmpy loads every FMI 3.0 function, model exchange ones included)."""
    from fmpy.fmi3 import FMU3Slave

    class Slave(FMU3Slave):
        def _loadFunctions(self):
            dll = self.dll

            class Loaded:  # the library, with a stub that raises for a missing symbol
                def __getattr__(self, name):
                    try:
                        return getattr(dll, name)
                    except AttributeError:
                        return _missing(name)

            self.dll = Loaded()
            try:
                super()._loadFunctions()
            finally:
                self.dll = dll
            for name in _FMI3_REQUIRED:
                if getattr(self._functions.get(name), "missing", False):
                    raise CosimError(f"the FMU's binary has no {name}")

    return Slave(**kwargs)


def _missing(name: str):
    def call(*args):
        raise CosimError(f"the FMU's binary has no {name}")

    call.missing = True
    return call


class FmuInstance:
    """One FMU instance driven through fmpy's :class:`FMU2Slave` (or :class:`FMU3Slave`).

    Parameters
    ----------
    path : path
        The ``.fmu`` file.
    instance_name : str
        Name of the instance (``structure``, ``actuator``, ...).
    label : str, optional
        How error messages name the FMU (default ``<model name> FMU``; a
        user's FMU is named by its role and file).

    Attributes
    ----------
    model : str
        The FMU's model name.
    variables : dict
        fmpy's model variables by name.
    failed : bool
        Set when an FMI call failed; the instance must then be replaced.
    fmi3 : bool
        An FMI 3.0 co-simulation FMU.
    """

    def __init__(self, path: str | os.PathLike, instance_name: str, label: str | None = None):
        import_fmpy()  # lazy: fmpy, as above
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(path)
        self.instance_name = instance_name
        unzipdir = extract_fmu(self.path)
        # not validated: a user's FMU is checked for what rths needs (rths.fmi.userfmu)
        md = read_model_description(unzipdir, validate=False)
        if md.coSimulation is None:
            raise CosimError(f"{self.path}: not a co-simulation FMU")
        self.model = md.modelName
        self.label = label or f"{self.model} FMU"
        self.model_description = md
        self.variables = {v.name: v for v in md.modelVariables}
        self.fmi3 = str(md.fmiVersion).startswith("3")
        kwargs = dict(
            guid=md.guid,
            unzipDirectory=unzipdir,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )
        try:
            self.fmu = _fmu3_slave(**kwargs) if self.fmi3 else FMU2Slave(**kwargs)
        except CosimError as exc:
            raise CosimError(f"{self.label}: {exc}", fmu=self.model) from None
        # a PyDLL handle on the same library: calls keep the GIL (pythonfmu takes it
        # anyway) instead of releasing and re-acquiring it around every FMI call
        lib = ctypes.PyDLL(self.fmu.dll._name)
        if self.fmi3:
            self.env, self.log = _new_sink()
            self.callbacks = None
            self._fmi3_functions(lib)
        else:
            self.set_real = lib.fmi2SetReal
            self.get_real = lib.fmi2GetReal
            self.do_step = lib.fmi2DoStep
            self.do_step.argtypes = [ctypes.c_void_p, _F64, _F64, ctypes.c_int]
            for f in (self.set_real, self.get_real, self.do_step):
                f.restype = ctypes.c_int
            self.callbacks, self.log = _make_callbacks()
        self.component = None
        self.failed = False
        self.corrupt = False
        self.fresh = False
        self.instantiate()

    def _fmi3_functions(self, lib) -> None:
        """``set_real``, ``get_real``, ``do_step`` with the FMI 2.0 signatures the
        master's loop calls, over the FMI 3.0 functions (scalar Float64 only)."""
        from . import compiled

        self._shim = None
        shims = compiled.fmi3_shims()
        if shims is not None:
            # the loops pass the shim block as the component (see rths.fmi.compiled)
            import numpy as np

            self._shim = np.zeros(compiled.SHIM_SLOTS, np.int64)
            for k, name in enumerate(("fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep"), 1):
                self._shim[k] = compiled.function_address(lib, name)
            self.set_real, self.get_real, self.do_step = shims[:3]
            return
        _B = ctypes.c_bool
        set64, get64, step = lib.fmi3SetFloat64, lib.fmi3GetFloat64, lib.fmi3DoStep
        set64.restype = get64.restype = step.restype = ctypes.c_int
        step.argtypes = [ctypes.c_void_p, _F64, _F64, _B] + [ctypes.POINTER(_B)] * 3
        step.argtypes += [ctypes.POINTER(_F64)]
        event, terminate, early, last = _B(), _B(), _B(), _F64()
        pe, pt, pr, pl = (ctypes.pointer(x) for x in (event, terminate, early, last))

        def set_real(c, vrs, nvr, values):
            return set64(c, vrs, nvr, values, nvr)

        def get_real(c, vrs, nvr, values):
            return get64(c, vrs, nvr, values, nvr)

        def do_step(c, t, h, flag):
            # noSetFMUStatePriorToCurrentPoint = True: rths never goes back
            status = step(c, t, h, True, pe, pt, pr, pl)
            if status <= 1 and (terminate.value or early.value):
                return STEP_ENDED if terminate.value else STEP_ENDED + 1
            return status

        self.set_real, self.get_real, self.do_step = set_real, get_real, do_step

    # -- life cycle
    def instantiate(self) -> None:
        """Create the FMU instance (logging on: the FMUs log only problems)."""
        self.log.clear()
        if self.fmi3:
            self._instantiate3()
            return
        try:
            self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        except Exception as exc:
            raise self._error("fmi2Instantiate", None, None, str(exc)) from None
        self.component = ctypes.c_void_p(self.fmu.component)
        self.failed = False
        self.corrupt = False
        self.fresh = True

    def _instantiate3(self) -> None:
        """fmi3InstantiateCoSimulation: no event mode, no early return, this instance's sink."""
        from fmpy.fmi3 import fmi3ValueReference

        logger, intermediate = _c_functions3()
        resources = os.path.join(self.fmu.unzipDirectory, "resources") + os.path.sep
        try:
            component = self.fmu.fmi3InstantiateCoSimulation(
                self.instance_name.encode("utf-8"),
                self.fmu.guid.encode("utf-8"),
                resources.encode("utf-8"),
                False,  # visible
                True,  # loggingOn: the FMUs log only problems
                False,  # eventModeUsed
                False,  # earlyReturnAllowed
                (fmi3ValueReference * 0)(),
                0,
                ctypes.c_void_p(self.env),
                logger,
                intermediate,
            )
        except Exception as exc:
            raise self._error("fmi3InstantiateCoSimulation", None, None, str(exc)) from None
        if not component:
            raise self._error("fmi3InstantiateCoSimulation", None, None, "it returned NULL")
        self.fmu.component = component
        if self._shim is not None:
            self._shim[0] = component
            self.component = ctypes.c_void_p(self._shim.ctypes.data)
        else:
            self.component = ctypes.c_void_p(component)
        self.failed = False
        self.corrupt = False
        self.fresh = True

    def free(self) -> None:
        """Free the instance (the library stays loaded for the next one).

        An instance that returned fmi2Error or fmi2Fatal is abandoned, not freed:
        FMI allows no call after fmi2Fatal, and pythonfmu (0.7) has already
        released the instance's Python objects when it reported the exception,
        so fmi2FreeInstance or fmi2Reset would release them a second time and
        corrupt the interpreter. The C++ shell (a few hundred bytes) is leaked.
        """
        if self.component is not None:
            if self.corrupt:
                _ABANDONED.append((self.fmu.component, self.callbacks))
            elif self.fmi3:
                self.fmu.fmi3FreeInstance(self.fmu.component)
                if self._shim is not None:
                    self._shim[0] = 0
            else:
                self.fmu.fmi2FreeInstance(self.fmu.component)
            self.component = None

    def replace(self) -> None:
        """Discard this (failed) instance and create a new one."""
        self.free()
        self.instantiate()

    def refs(self, *names: str):
        """A value-reference array of Real variables, and its length as ``size_t``."""
        vrs = []
        for name in names:
            var = self.variables.get(name)
            if var is None:
                raise CosimError(f"{self.model} FMU has no variable {name!r}")
            vrs.append(var.valueReference)
        return (_U32 * len(vrs))(*vrs), _SIZE(len(vrs))

    def initialize(self, parameters: Mapping[str, object], start_time: float = 0.0) -> None:
        """Reset (unless just instantiated), set ``parameters``, run initialisation.

        Each value is set with its variable's FMI type's fmpy setter
        (:data:`rths.fmi.values.TYPES`: Real, Integer, Boolean, Enumeration,
        String; FMI 3.0's Float32/64, Int8 ... UInt64 too), after that type's
        parser has read it.
        """
        if self.failed or self.component is None:
            self.replace()
        groups = self._parameter_groups(parameters)
        prefix = "fmi3" if self.fmi3 else "fmi2"
        function = f"{prefix}Reset"
        try:
            if not self.fresh:
                self.fmu.reset()
            self.fresh = False
            if self.fmi3:
                function = "fmi3EnterInitializationMode"
                self.fmu.enterInitializationMode(startTime=start_time)
            else:
                function = "fmi2SetupExperiment"
                self.fmu.setupExperiment(startTime=start_time)
            for setter, (vrs, values) in groups.items():
                function = prefix + setter[0].upper() + setter[1:]
                getattr(self.fmu, setter)(vrs, values)
            if not self.fmi3:
                function = "fmi2EnterInitializationMode"
                self.fmu.enterInitializationMode()
            function = f"{prefix}ExitInitializationMode"
            self.fmu.exitInitializationMode()
        except Exception as exc:
            status = getattr(exc, "status", None)
            raise self._error(function, status, start_time, str(exc)) from None

    def _parameter_groups(self, parameters: Mapping[str, object]) -> dict[str, tuple[list, list]]:
        """``{fmpy setter: (value references, values)}``, in the table's order of types."""
        groups: dict[str, tuple[list, list]] = {
            setter: ([], [])
            for entry in fmi_values.TYPES.values()
            if (setter := entry.setter(self.fmi3)) is not None
        }
        for name, value in parameters.items():
            var = self.variables.get(name)
            if var is None or var.causality != "parameter":
                raise CosimInputError(
                    f"{self.label} has no parameter {name!r}",
                    fmu=self.model,
                    instance=self.instance_name,
                )
            try:
                entry = fmi_values.fmi_type(var, self.fmi3)
                typed = entry.parse(value, var)
            except fmi_values.ValueRefused as exc:
                raise CosimInputError(
                    f"{self.label}: parameter {name} ({var.type}): {value!r} {exc}",
                    fmu=self.model,
                    instance=self.instance_name,
                ) from None
            vrs, values = groups[entry.setter(self.fmi3)]
            vrs.append(var.valueReference)
            values.append(typed)
        return {setter: group for setter, group in groups.items() if group[0]}

    def get(self, *names: str) -> list[float]:
        """Read Real (FMI 3.0: Float64) variables (outside the hot loop)."""
        vrs, n = self.refs(*names)
        values = (_F64 * len(names))()
        status = self.get_real(self.component, vrs, n, values)
        if status > 1:
            raise self._error("fmi2GetReal", status, None)
        return list(values)

    # -- errors
    def _error(
        self, function: str, status: int | None, time: float | None, detail: str = ""
    ) -> CosimError:
        """The exception for a failed call; marks the instance failed (and corrupt
        after fmi2Error/fmi2Fatal, see :meth:`free`)."""
        self.failed = True
        if self.fmi3:
            # FMI 3.0 (no pythonfmu): an instance after an error is freed, after fatal not
            self.corrupt = status == 4
            for old, new in _FMI3_NAMES:
                function = function.replace(old, new)
        elif status is None or status >= 3:
            self.corrupt = True
        messages, input_error = [], False
        if status in _ENDED_BY:
            self.log.append(
                (3, f"fmi3DoStep set {_ENDED_BY[status]} (rths steps to the end of the record)")
            )
        own = re.compile(
            rf"^{re.escape(self.model)} '{re.escape(self.instance_name)}' at t = [^:]*: "
        )
        for _, text in list(self.log):
            message, cls = _clean_message(text)
            message = own.sub("", message) if time is not None else message
            if message not in messages:  # the FMU logs a reason, pythonfmu repeats it
                messages.append(message)
            input_error |= cls == "RthsInputError"
        self.log.clear()
        label = _STATUS[status] if status is not None and 0 <= status < len(_STATUS) else "failure"
        where = f" at t = {time:.10g} s" if time is not None else ""
        verb = "ended the run" if status in _ENDED_BY else f"returned {label}"
        head = f"{self.label} (instance '{self.instance_name}'): {function} {verb}{where}"
        if input_error:
            # the FMU's message already names it, the instance and the parameter
            text = "; ".join(messages)
            cls = CosimInputError
        else:
            text = head + (
                ": " + "; ".join(messages) if messages else (f": {detail}" if detail else "")
            )
            cls = CosimError
        return cls(
            text,
            fmu=self.model,
            instance=self.instance_name,
            function=function,
            time=time,
            status=status,
            messages=messages,
        )

    def fail(self, function: str, status: int, time: float) -> CosimError:
        """The exception for a failed hot-loop call."""
        return self._error(function, status, time)


__all__ = [
    "CosimError",
    "CosimInputError",
    "FmuInstance",
    "extract_fmu",
]
