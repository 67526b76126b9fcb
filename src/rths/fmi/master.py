"""Co-simulation master of the RTHS loop (fmpy, FMI 2.0) and the FMU engine.

The master drives Structure.fmu, Actuator.fmu and Specimen.fmu (and
optionally a GroundMotion.fmu) through fmpy's low-level :class:`FMU2Slave`:
each FMU is extracted once per process and instantiated once; between runs
it is reset (``fmi2Reset``), its parameters are set again and it goes through
initialisation. The hot loop calls the FMI functions directly, with value
reference arrays and one shared value buffer built once, so that the output
buffer of one FMU *is* the input buffer of the next (no copies in Python).

Coupling
--------
``gauss-seidel`` (default), one communication step t_i -> t_{i+1}::

    Structure  (inputs r_i, a_g,i)   -> x_{i+1}
    Actuator   (command x_{i+1})     -> x_m,{i+1}
    Specimen   (displacement x_m,{i+1}) -> r_{i+1}
    a_g,{i+1} from the motion array (or GroundMotion.fmu)

This is the native engine's step order: with zero actuator delay the
co-simulation is the monolithic solution and equals :class:`rths.engine.NativeEngine`
to round-off; the only delay in the loop is the actuator's.

``jacobi``: every FMU reads the outputs of the others at t_i, then all step
(what fixed-step masters such as libcosim do). The actuator then receives
x_i as the command for t_{i+1} (one step late) and the specimen x_m,i (one
more): the structure -> actuator -> specimen loop gains exactly two
communication steps of pure delay. Because the delay is an integer number of
samples and the specimen is rate-independent, Jacobi with actuator delay
``tau - 2 dt`` reproduces Gauss-Seidel with ``tau`` (compensators set to
assume ``tau``): :func:`jacobi_actuator` does that accounting.

Errors
------
A failing FMI call raises :class:`CosimError` naming the FMU, the instance,
the function and the simulation time, with the messages the FMU logged;
invalid parameters, rejected by an FMU at initialisation, raise
:class:`CosimInputError` (also a :class:`rths.errors.RthsInputError`). An
instance that failed is replaced before the next run, never reused (after
fmi2Error/fmi2Fatal it is abandoned, not freed: see :meth:`FmuInstance.free`).
"""

from __future__ import annotations

import ast
import atexit
import collections
import ctypes
import itertools
import math
import os
import re
import shutil
import tempfile
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import RthsInputError
from ..physics import boucwen, integrators
from ..physics.actuators import Actuator
from ..simulation.engine import HISTORY_ROWS, SUMMARY_FIELDS, RawRun
from ..simulation.system import System

GAUSS_SEIDEL = "gauss-seidel"
JACOBI = "jacobi"
COUPLINGS = (GAUSS_SEIDEL, JACOBI)

#: Communication steps of artificial delay Jacobi adds around the loop.
JACOBI_LOOP_STEPS = 2

_STATUS = ("ok", "warning", "discard", "error", "fatal", "pending")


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


def coupling_name(name: str) -> str:
    """Canonical coupling name (``gauss-seidel``/``gs``, ``jacobi``)."""
    key = str(name).strip().lower().replace("_", "-")
    if key in ("gauss-seidel", "gs", "seidel"):
        return GAUSS_SEIDEL
    if key == "jacobi":
        return JACOBI
    raise RthsInputError(f"unknown coupling {name!r}; known: {', '.join(COUPLINGS)}")


def jacobi_loop_delay(dt: float) -> float:
    """Artificial delay [s] a Jacobi master adds around structure -> actuator -> specimen."""
    return JACOBI_LOOP_STEPS * float(dt)


def jacobi_actuator(actuator: Actuator, dt: float) -> Actuator:
    """The actuator a Jacobi master needs to reproduce ``actuator`` under Gauss-Seidel.

    Its delay is reduced by the loop delay :func:`jacobi_loop_delay`, and its
    compensator is told the full delay (it must compensate the loop delay
    too). Exact for the pure-delay model: the loop delay is two whole
    samples, and shifting the command history by whole samples commutes with
    the (linear, time-invariant) compensators and with the rate-independent
    specimen.

    Parameters
    ----------
    actuator : Actuator
        The actuator of the Gauss-Seidel (or native) run, delay tau [s].
    dt : float
        Communication step [s].

    Raises
    ------
    RthsInputError
        If tau < 2 dt (a Jacobi loop cannot be faster than two steps) or the
        model is the first-order lag (its lag cannot absorb a pure delay).
    """
    actuator.validate()
    loop = jacobi_loop_delay(dt)
    if actuator.model != "pure-delay":
        raise RthsInputError(
            f"the Jacobi loop delay ({loop:g} s) is a pure delay; it cannot be accounted for "
            f"in a {actuator.model} actuator"
        )
    if actuator.delay < loop * (1.0 - 1e-12):
        raise RthsInputError(
            f"a Jacobi master cannot run an actuator delay of {actuator.delay:g} s: the loop "
            f"alone delays by {loop:g} s (2 communication steps)"
        )
    tau_c = actuator.delay if actuator.compensation_delay is None else actuator.compensation_delay
    compensation_delay = None if actuator.compensation == "none" else tau_c
    return replace(
        actuator, delay=max(actuator.delay - loop, 0.0), compensation_delay=compensation_delay
    )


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


def _make_callbacks():
    """fmi2CallbackFunctions of one instance, and the sink its log messages go to."""
    from fmpy.fmi2 import fmi2CallbackFunctions

    logger, alloc, free, step_finished = _c_functions()
    env = next(_ENV_IDS)
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = logger
    callbacks.allocateMemory = alloc
    callbacks.freeMemory = free
    callbacks.stepFinished = step_finished
    callbacks.componentEnvironment = env
    sink = collections.deque(maxlen=64)
    _SINKS[env] = sink
    return callbacks, sink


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


def extract_fmu(path: str | os.PathLike) -> str:
    """Extract an FMU once per process (per file version); returns the directory."""
    import fmpy

    path = Path(path).resolve()
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size, os.getpid())
    found = _EXTRACTED.get(key)
    if found is not None and os.path.isdir(found):
        return found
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


class FmuInstance:
    """One FMU instance driven through fmpy's :class:`FMU2Slave`.

    Parameters
    ----------
    path : path
        The ``.fmu`` file.
    instance_name : str
        Name of the instance (``structure``, ``actuator``, ...).

    Attributes
    ----------
    model : str
        The FMU's model name.
    variables : dict
        fmpy's model variables by name.
    failed : bool
        Set when an FMI call failed; the instance must then be replaced.
    """

    def __init__(self, path: str | os.PathLike, instance_name: str):
        from fmpy import read_model_description
        from fmpy.fmi2 import FMU2Slave

        self.path = Path(path)
        self.instance_name = instance_name
        unzipdir = extract_fmu(self.path)
        md = read_model_description(unzipdir)
        if md.coSimulation is None:
            raise CosimError(f"{self.path}: not a co-simulation FMU")
        self.model = md.modelName
        self.model_description = md
        self.variables = {v.name: v for v in md.modelVariables}
        self.fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=unzipdir,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=instance_name,
        )
        # a PyDLL handle on the same library: calls keep the GIL (pythonfmu takes it
        # anyway) instead of releasing and re-acquiring it around every FMI call
        lib = ctypes.PyDLL(self.fmu.dll._name)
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

    # -- life cycle
    def instantiate(self) -> None:
        """Create the FMU instance (logging on: the FMUs log only problems)."""
        self.log.clear()
        try:
            self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)
        except Exception as exc:
            raise self._error("fmi2Instantiate", None, None, str(exc)) from None
        self.component = ctypes.c_void_p(self.fmu.component)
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

    def initialize(self, parameters: Mapping[str, float | str], start_time: float = 0.0) -> None:
        """Reset (unless just instantiated), set ``parameters``, run initialisation."""
        if self.failed or self.component is None:
            self.replace()
        reals, real_vrs, strings, string_vrs = [], [], [], []
        for name, value in parameters.items():
            var = self.variables.get(name)
            if var is None or var.causality != "parameter":
                raise CosimInputError(
                    f"{self.model} FMU has no parameter {name!r}",
                    fmu=self.model,
                    instance=self.instance_name,
                )
            if var.type == "String":
                string_vrs.append(var.valueReference)
                strings.append(str(value))
            else:
                real_vrs.append(var.valueReference)
                reals.append(float(value))
        function = "fmi2Reset"
        try:
            if not self.fresh:
                self.fmu.reset()
            self.fresh = False
            function = "fmi2SetupExperiment"
            self.fmu.setupExperiment(startTime=start_time)
            function = "fmi2SetReal"
            if real_vrs:
                self.fmu.setReal(real_vrs, reals)
            function = "fmi2SetString"
            if string_vrs:
                self.fmu.setString(string_vrs, strings)
            function = "fmi2EnterInitializationMode"
            self.fmu.enterInitializationMode()
            function = "fmi2ExitInitializationMode"
            self.fmu.exitInitializationMode()
        except Exception as exc:
            status = getattr(exc, "status", None)
            raise self._error(function, status, start_time, str(exc)) from None

    def get(self, *names: str) -> list[float]:
        """Read Real variables (outside the hot loop)."""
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
        if status is None or status >= 3:
            self.corrupt = True
        messages, input_error = [], False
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
        head = f"{self.model} FMU (instance '{self.instance_name}'): {function} returned {label}{where}"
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


# ----------------------------------------------------------------------------- system
@dataclass
class CosimRun:
    """What :meth:`CosimSystem.run` returns (physical units).

    Attributes
    ----------
    steps : int
        Communication points computed, t_0 included.
    stable : bool
    peak_displacement, peak_measured_displacement : float
        [m]
    peak_restoring_force : float
        [N]
    peak_hysteretic_displacement : float
        max |z| in physical units [m].
    max_abs_error, sum_sq_error, sum_sq_exact : float
        Against ``x_exact`` [m], [m2], [m2] (0 without it).
    hysteretic_energy : float
        At the end [J].
    history : dict of numpy.ndarray or None
        ``displacement``, ``measured_displacement``, ``restoring_force``,
        ``velocity``, ``acceleration`` at t_i = i dt.
    """

    steps: int
    stable: bool
    peak_displacement: float
    peak_measured_displacement: float
    peak_restoring_force: float
    peak_hysteretic_displacement: float
    max_abs_error: float
    sum_sq_error: float
    sum_sq_exact: float
    hysteretic_energy: float
    history: dict | None


class CosimSystem:
    """The RTHS loop of FMU instances, configured and run by the master.

    Parameters
    ----------
    fmus : mapping
        ``{"Structure": path, "Actuator": path, "Specimen": path}``.
    groundmotion : path, optional
        A GroundMotion.fmu; then :meth:`run` takes the motion from it.
    """

    def __init__(self, fmus: Mapping[str, str | os.PathLike], groundmotion=None):
        self.structure = FmuInstance(fmus["Structure"], "structure")
        self.actuator = FmuInstance(fmus["Actuator"], "actuator")
        self.specimen = FmuInstance(fmus["Specimen"], "specimen")
        self.groundmotion = (
            None if groundmotion is None else FmuInstance(groundmotion, "groundmotion")
        )
        self.lock = threading.RLock()
        self.dt = None
        # value references, built once
        s, a, p = self.structure, self.actuator, self.specimen
        self._vr_s_in = s.refs("ground_acceleration", "restoring_force")
        self._vr_s_x = s.refs("displacement")
        self._vr_s_va = s.refs("velocity", "acceleration")
        self._vr_s_a = s.refs("acceleration")
        self._vr_a_in = a.refs("command")
        self._vr_a_out = a.refs("measured_displacement")
        self._vr_p_in = p.refs("displacement")
        self._vr_p_out = p.refs("restoring_force", "hysteretic_displacement")
        self._vr_p_e = p.refs("hysteretic_energy")
        if self.groundmotion is not None:
            self._vr_g = self.groundmotion.refs("ground_acceleration")
        # The shared buffer. Slots: 0 a_g | 1 r | 2 z | 3 x | 4 x_m | 5 v | 6 a.
        # Structure inputs (a_g, r) are slots 0-1, the specimen writes (r, z) into
        # slots 1-2, the structure x into 3 which the actuator reads, the actuator
        # x_m into 4 which the specimen reads.
        self.buffer = (_F64 * 8)()
        base = ctypes.addressof(self.buffer)
        self._ptr = [ctypes.cast(base + 8 * k, ctypes.POINTER(_F64)) for k in range(8)]

    @property
    def instances(self) -> list[FmuInstance]:
        items = [self.structure, self.actuator, self.specimen]
        return items + ([self.groundmotion] if self.groundmotion is not None else [])

    @property
    def failed(self) -> bool:
        return any(inst.failed for inst in self.instances)

    def configure(self, parameters: Mapping[str, Mapping[str, float | str]]) -> None:
        """Reset every instance and initialise it with ``parameters`` (by component).

        A failed instance is replaced, never reused.
        """
        dt = parameters["structure"].get("step_size", integrators.DEFAULT_DT)
        self.dt = float(dt)
        for inst, role in (
            (self.structure, "structure"),
            (self.actuator, "actuator"),
            (self.specimen, "specimen"),
        ):
            inst.initialize(parameters.get(role, {}))
        if self.groundmotion is not None:
            self.groundmotion.initialize(parameters.get("groundmotion", {}))

    # -- the run
    def run(
        self,
        ag: np.ndarray | None = None,
        coupling: str = GAUSS_SEIDEL,
        x_exact: np.ndarray | None = None,
        record: bool = False,
        limit: float = math.inf,
        steps: int | None = None,
    ) -> CosimRun:
        """Run the configured system over a motion.

        Parameters
        ----------
        ag : numpy.ndarray, optional
            Ground acceleration [m/s2] at t_i = i dt; None with a GroundMotion FMU.
        coupling : {"gauss-seidel", "jacobi"}
        x_exact : numpy.ndarray, optional
            Reference displacement [m] for the error sums.
        record : bool
            Keep the histories.
        limit : float
            |x| beyond which the run is declared unstable and stopped [m].
        steps : int, optional
            Number of communication points (default: ``len(ag)``, or the
            GroundMotion FMU's record length).
        """
        coupling = coupling_name(coupling)
        gm = self.groundmotion
        if ag is None:
            if gm is None:
                raise RthsInputError("a run needs a ground motion (array or GroundMotion FMU)")
            agl = None
            if steps is None:
                exp = gm.model_description.defaultExperiment
                steps = int(round(float(exp.stopTime) / float(exp.stepSize))) + 1
        else:
            agl = np.ascontiguousarray(ag, dtype=np.float64).tolist()
            if steps is None:
                steps = len(agl)
            elif steps > len(agl):
                raise RthsInputError(f"{steps} steps requested from a motion of {len(agl)} samples")
        if steps < 2:
            raise RthsInputError("a run needs at least two samples")
        exact = None
        if x_exact is not None and len(x_exact) == steps:
            exact = np.ascontiguousarray(x_exact, dtype=np.float64).tolist()
        with self.lock:
            return self._loop(agl, steps, coupling == JACOBI, exact, record, float(limit))

    def _loop(self, agl, n, jacobi, exact, record, limit) -> CosimRun:
        S, A, P, G = self.structure, self.actuator, self.specimen, self.groundmotion
        if self.failed:
            raise CosimError("configure() the system again after a failure")
        buf = self.buffer
        p0, p1, p3, p4, p5, p6 = (self._ptr[k] for k in (0, 1, 3, 4, 5, 6))
        cS, cA, cP = S.component, A.component, P.component
        sS, dS, gS = S.set_real, S.do_step, S.get_real
        sA, dA, gA = A.set_real, A.do_step, A.get_real
        sP, dP, gP = P.set_real, P.do_step, P.get_real
        vSin, nSin = self._vr_s_in
        vSx, nSx = self._vr_s_x
        vSva, nSva = self._vr_s_va
        vAin, nAin = self._vr_a_in
        vAout, nAout = self._vr_a_out
        vPin, nPin = self._vr_p_in
        vPout, nPout = self._vr_p_out
        h = self.dt
        inf = math.inf
        isfinite = math.isfinite

        # t_0: the outputs after initialisation
        if (s := gS(cS, vSx, nSx, p3)) > 1:
            raise S.fail("fmi2GetReal", s, 0.0)
        if (s := gA(cA, vAout, nAout, p4)) > 1:
            raise A.fail("fmi2GetReal", s, 0.0)
        if (s := gP(cP, vPout, nPout, p1)) > 1:
            raise P.fail("fmi2GetReal", s, 0.0)
        if G is not None:
            cG, dG, gG = G.component, G.do_step, G.get_real
            vG, nG = self._vr_g
            if (s := gG(cG, vG, nG, p0)) > 1:
                raise G.fail("fmi2GetReal", s, 0.0)
        else:
            buf[0] = agl[0]
        if record:
            hx, hxm, hr, hv, ha = [buf[3]], [buf[4]], [0.0], [], []
        peak_x = peak_xm = peak_r = peak_z = 0.0
        max_err = sum_e2 = sum_x2 = 0.0
        # values of the previous step, committed once its acceleration is known finite
        cx = cxm = cr = cz = ce = cex = 0.0
        stable = True
        steps = n
        compare = exact is not None
        i = 1
        for i in range(1, n):
            t = (i - 1) * h
            if record:
                # v, a at t_{i-1} from the inputs just placed: the native engine's state
                if sS(cS, vSin, nSin, p0) > 1 or gS(cS, vSva, nSva, p5) > 1:
                    raise S.fail("fmi2SetReal/fmi2GetReal", 2, t)
                hv.append(buf[5])
                ha.append(buf[6])
            if jacobi:
                # every FMU reads the others' outputs at t_{i-1}, then all step
                if (s := sS(cS, vSin, nSin, p0)) > 1:
                    raise S.fail("fmi2SetReal", s, t)
                if (s := sA(cA, vAin, nAin, p3)) > 1:
                    raise A.fail("fmi2SetReal", s, t)
                if (s := sP(cP, vPin, nPin, p4)) > 1:
                    raise P.fail("fmi2SetReal", s, t)
                if (s := dS(cS, t, h, 1)) > 1:
                    if self._diverged(t):
                        stable, steps = False, i
                        break
                    raise S.fail("fmi2DoStep", s, t)
                if (s := dA(cA, t, h, 1)) > 1:
                    raise A.fail("fmi2DoStep", s, t)
                if (s := dP(cP, t, h, 1)) > 1:
                    raise P.fail("fmi2DoStep", s, t)
                if (s := gS(cS, vSx, nSx, p3)) > 1:
                    raise S.fail("fmi2GetReal", s, t)
                if (s := gA(cA, vAout, nAout, p4)) > 1:
                    raise A.fail("fmi2GetReal", s, t)
                if (s := gP(cP, vPout, nPout, p1)) > 1:
                    raise P.fail("fmi2GetReal", s, t)
            else:
                # Gauss-Seidel: structure -> actuator -> specimen within the step
                if (s := sS(cS, vSin, nSin, p0)) > 1:
                    raise S.fail("fmi2SetReal", s, t)
                if (s := dS(cS, t, h, 1)) > 1:
                    if self._diverged(t):
                        stable, steps = False, i
                        break
                    raise S.fail("fmi2DoStep", s, t)
                if (s := gS(cS, vSx, nSx, p3)) > 1:
                    raise S.fail("fmi2GetReal", s, t)
                if (s := sA(cA, vAin, nAin, p3)) > 1:
                    raise A.fail("fmi2SetReal", s, t)
                if (s := dA(cA, t, h, 1)) > 1:
                    raise A.fail("fmi2DoStep", s, t)
                if (s := gA(cA, vAout, nAout, p4)) > 1:
                    raise A.fail("fmi2GetReal", s, t)
                if (s := sP(cP, vPin, nPin, p4)) > 1:
                    raise P.fail("fmi2SetReal", s, t)
                if (s := dP(cP, t, h, 1)) > 1:
                    raise P.fail("fmi2DoStep", s, t)
                if (s := gP(cP, vPout, nPout, p1)) > 1:
                    raise P.fail("fmi2GetReal", s, t)
            # the structure stepped: the acceleration at t_{i-1} was finite, so step
            # i-1 counts (the native engine's order of checks)
            if cx > peak_x:
                peak_x = cx
            if cxm > peak_xm:
                peak_xm = cxm
            if cr > peak_r:
                peak_r = cr
            if cz > peak_z:
                peak_z = cz
            if ce > max_err:
                max_err = ce
            sum_e2 += ce * ce
            sum_x2 += cex
            x = buf[3]
            xm = buf[4]
            r = buf[1]
            if record:
                hx.append(x)
                hxm.append(xm)
                hr.append(r)
            if not (abs(x) <= limit and abs(r) < inf):
                stable, steps = False, i + 1
                if record:
                    # v, a of the failed step, as the native engine records them
                    if G is None:
                        buf[0] = agl[i]
                    elif dG(cG, t, h, 1) > 1 or gG(cG, vG, nG, p0) > 1:
                        raise G.fail("fmi2DoStep/fmi2GetReal", 2, t)
                    if sS(cS, vSin, nSin, p0) <= 1 and gS(cS, vSva, nSva, p5) <= 1:
                        hv.append(buf[5])
                        ha.append(buf[6])
                break
            cx = abs(x)
            cxm = abs(xm)
            cr = abs(r)
            cz = abs(buf[2])
            if compare:
                xe = exact[i]
                ce = abs(x - xe)
                cex = xe * xe
            # a_g at t_i for the structure's next step
            if G is None:
                buf[0] = agl[i]
            else:
                if (s := dG(cG, t, h, 1)) > 1:
                    raise G.fail("fmi2DoStep", s, t)
                if (s := gG(cG, vG, nG, p0)) > 1:
                    raise G.fail("fmi2GetReal", s, t)
        else:
            # the last step's acceleration (the native engine checks it too)
            t = (n - 1) * h
            if sS(cS, vSin, nSin, p0) > 1 or gS(cS, vSva, nSva, p5) > 1:
                raise S.fail("fmi2SetReal/fmi2GetReal", 2, t)
            if record:
                hv.append(buf[5])
                ha.append(buf[6])
            if isfinite(buf[6]):
                peak_x = max(peak_x, cx)
                peak_xm = max(peak_xm, cxm)
                peak_r = max(peak_r, cr)
                peak_z = max(peak_z, cz)
                max_err = max(max_err, ce)
                sum_e2 += ce * ce
                sum_x2 += cex
            else:
                stable = False
        if not stable and record:
            k = steps
            hx, hxm, hr = hx[:k], hxm[:k], hr[:k]
            while len(hv) < k:  # a run stopped by a diverged structure step
                hv.append(math.nan)
                ha.append(math.nan)
            hv, ha = hv[:k], ha[:k]
        (energy,) = P.get("hysteretic_energy")
        history = None
        if record:
            history = {
                "displacement": np.asarray(hx),
                "measured_displacement": np.asarray(hxm),
                "restoring_force": np.asarray(hr),
                "velocity": np.asarray(hv),
                "acceleration": np.asarray(ha),
            }
        return CosimRun(
            steps=int(steps),
            stable=bool(stable),
            peak_displacement=peak_x,
            peak_measured_displacement=peak_xm,
            peak_restoring_force=peak_r,
            peak_hysteretic_displacement=peak_z,
            max_abs_error=max_err,
            sum_sq_error=sum_e2,
            sum_sq_exact=sum_x2,
            hysteretic_energy=energy,
            history=history,
        )

    def _diverged(self, t: float) -> bool:
        """Did the structure refuse the step because its acceleration diverged?

        The Structure FMU completes the state at t_{i-1} with the inputs before
        predicting; a non-finite acceleration there is the native engine's
        instability at step i-1, not an error.
        """
        S = self.structure
        if not (math.isfinite(self.buffer[0]) and math.isfinite(self.buffer[1])):
            return False  # a non-finite input: the FMU's error, reported as such
        vrs, n = self._vr_s_a
        value = (_F64 * 1)()
        if S.get_real(S.component, vrs, n, value) > 1 or math.isfinite(value[0]):
            return False
        S.failed = True  # it refuses further steps: replace it before the next run
        S.log.clear()
        return True


# ----------------------------------------------------------------------------- System -> FMU parameters
def fmu_parameters(system: System) -> dict[str, dict[str, float | str]]:
    """FMU parameters, by component, of one :class:`~rths.system.System`.

    The one place a system becomes FMU parameters. Every value is the very
    value the native engine packs (:func:`rths.engine.pack`), and each FMU
    packs its parameters with the same ``pack`` function, so the FMUs run
    with the native engine's coefficients bit for bit: the Structure FMU gets
    f, zeta, m, the integrator and dt; the Actuator FMU the actuator and dt;
    the Specimen FMU k, the energy's omega, u_y, the preset and the Bouc-Wen
    parameters that differ from the preset's.

    Returns
    -------
    dict
        ``{"structure": {...}, "actuator": {...}, "specimen": {...}}`` keyed by
        the FMU variable names of docs/fmi.md.
    """
    structure, specimen, actuator = system.structure, system.specimen, system.actuator
    dt = float(system.dt)
    s = {
        "natural_frequency": float(structure.natural_frequency),
        "damping_ratio": float(structure.damping_ratio),
        "mass": float(structure.mass),
        "integrator": str(system.integrator),
        "step_size": dt,
    }
    a = {
        "delay": float(actuator.delay),
        "model": actuator.model,
        "compensation": actuator.compensation,
        # the FMU's spelling of "None: equal to the delay"
        "compensation_delay": -1.0
        if actuator.compensation_delay is None
        else float(actuator.compensation_delay),
        "step_size": dt,
    }
    p: dict[str, float | str] = {
        "stiffness": float(specimen.stiffness),
        "omega": float(specimen.omega),
        "preset": specimen.preset,
        "energy_normalisation": specimen.energy_normalisation,
    }
    parameters = specimen.parameters
    if parameters is not None:
        if specimen.yield_displacement is None:
            raise RthsInputError(f"the {specimen.preset} specimen needs a yield displacement")
        p["yield_displacement"] = float(specimen.yield_displacement)
        base = boucwen.PRESETS.get(specimen.preset)
        if base is None:  # not a Bouc-Wen preset: give every parameter
            p["preset"] = "none"
            base = boucwen.PRESETS["none"]
        for name in boucwen.PARAMETER_NAMES:
            value = float(getattr(parameters, name))
            if value != float(getattr(base, name)):
                p[name] = value
        if specimen.substep is not None:
            p["substep"] = float(specimen.substep)
    return {"structure": s, "actuator": a, "specimen": p}


# ----------------------------------------------------------------------------- engine
_SYSTEMS: dict[tuple, CosimSystem] = {}
_SYSTEMS_LOCK = threading.Lock()


def get_system(
    fmus: Mapping[str, str | os.PathLike] | None = None, groundmotion=None
) -> CosimSystem:
    """The process's cached :class:`CosimSystem` for these FMU files (built if needed)."""
    if fmus is None:
        from .build import ensure_fmus

        fmus = ensure_fmus()
    key = (
        os.getpid(),
        tuple(str(Path(fmus[m]).resolve()) for m in ("Structure", "Actuator", "Specimen")),
        None if groundmotion is None else str(Path(groundmotion).resolve()),
    )
    with _SYSTEMS_LOCK:
        system = _SYSTEMS.get(key)
        if system is None:
            system = CosimSystem(fmus, groundmotion)
            _SYSTEMS[key] = system
    return system


class FmuEngine:
    """The co-simulation engine: same interface and meaning as :class:`rths.engine.NativeEngine`.

    Parameters
    ----------
    coupling : {"gauss-seidel", "jacobi"}
        Master algorithm (see the module docstring). Gauss-Seidel reproduces
        the native engine; Jacobi adds two steps of loop delay.
    fmus : mapping, optional
        FMU files by model name; by default the cached build of
        :func:`rths.fmus.ensure_fmus`.
    """

    name = "fmu"

    def __init__(
        self, coupling: str = GAUSS_SEIDEL, fmus: Mapping[str, str | os.PathLike] | None = None
    ):
        self.coupling = coupling_name(coupling)
        self.fmus = fmus

    def system(self) -> CosimSystem:
        """The cached FMU instances this engine runs."""
        return get_system(self.fmus)

    def run(
        self,
        system: System,
        x_exact: np.ndarray | None = None,
        record: bool = False,
        limit: float = math.inf,
    ) -> RawRun:
        """Run one system (see :meth:`rths.engine.NativeEngine.run`)."""
        ag = system.ground_acceleration
        if ag is None:
            raise RthsInputError("the system has no ground motion to run")
        parameters = fmu_parameters(system)
        cosim = self.system()
        with cosim.lock:
            cosim.configure(parameters)
            out = cosim.run(ag, self.coupling, x_exact, record, limit)
        # back to the native engine's model units (the FMUs report physical ones)
        specimen = system.specimen
        values = {
            "steps": out.steps,
            "stable": out.stable,
            "peak_displacement": out.peak_displacement,
            "peak_measured_displacement": out.peak_measured_displacement,
            "peak_restoring_force": out.peak_restoring_force,
            "max_abs_error": out.max_abs_error,
            "sum_sq_error": out.sum_sq_error,
            "sum_sq_exact": out.sum_sq_exact,
            "energy_state": specimen.energy_state(out.hysteretic_energy),
            "peak_hysteretic": out.peak_hysteretic_displacement / specimen.displacement_scale,
        }
        summary = {name: values[name] for name in SUMMARY_FIELDS}
        history = None
        if record:
            history = np.vstack([out.history[row] for row in HISTORY_ROWS])
        return RawRun(summary, history)

    def run_batch(
        self,
        system: System,
        actuator_list: Sequence[Actuator],
        x_exact: np.ndarray | None = None,
        limit: float = math.inf,
    ) -> list[dict]:
        """Summaries of ``system`` run with each of ``actuator_list`` in turn."""
        return [
            self.run(system.with_actuator(a), x_exact=x_exact, limit=limit).summary
            for a in actuator_list
        ]


__all__ = [
    "COUPLINGS",
    "CosimError",
    "CosimInputError",
    "CosimRun",
    "CosimSystem",
    "FmuEngine",
    "FmuInstance",
    "GAUSS_SEIDEL",
    "JACOBI",
    "get_system",
    "jacobi_actuator",
    "fmu_parameters",
    "jacobi_loop_delay",
]
