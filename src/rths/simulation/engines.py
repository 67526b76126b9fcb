"""The one registry of engine names: ``native`` and ``fmu``.

Every command, study file and module that takes an engine name checks it
against :data:`ENGINES` and turns it into an engine with :func:`get_engine`.
The engines themselves are imported only when one is asked for, so this
module is cheap to import (the CLI's parsers list :data:`ENGINES`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol

from ..errors import RthsInputError
from .engine import NativeEngine  # lazy: numba compiles the kernels on first use

if TYPE_CHECKING:
    import numpy as np

    from .engine import RawRun
    from .system import System

#: The numba-compiled kernels in one loop (:class:`rths.simulation.engine.NativeEngine`).
NATIVE = "native"
#: The FMI co-simulation of the three FMUs (:class:`rths.fmi.engine.FmuEngine`).
FMU = "fmu"
#: Every engine name, the default first.
ENGINES = (NATIVE, FMU)

__all__ = ["ENGINES", "FMU", "NATIVE", "Engine", "check_engine", "get_engine"]


class Engine(Protocol):
    """What runs a :class:`~rths.simulation.system.System`."""

    name: str

    def run(
        self,
        system: System,
        x_exact: np.ndarray | None = None,
        record: bool = False,
        limit: float = math.inf,
    ) -> RawRun: ...


def check_engine(name: str, what: str | None = None) -> str:
    """``name`` if it is an engine name, else a one-line error (prefixed by ``what``)."""
    if name not in ENGINES:
        prefix = f"{what}: " if what else ""
        raise RthsInputError(f"{prefix}unknown engine {name!r}; known: {', '.join(ENGINES)}")
    return name


def get_engine(name: str, coupling: str = "gauss-seidel") -> Engine:
    """The engine called ``name`` (one of :data:`ENGINES`).

    ``coupling`` is the FMU master's algorithm (``gauss-seidel`` or ``jacobi``);
    the native engine is always the Gauss-Seidel step.
    """
    check_engine(name)
    if name == NATIVE:
        if coupling != "gauss-seidel":
            raise RthsInputError("the native engine has no coupling option: use --engine fmu")

        return NativeEngine()
    # lazy: the FMI master (and fmpy, pythonfmu's exit release) only for engine fmu
    from ..fmi.engine import FmuEngine

    return FmuEngine(coupling)
