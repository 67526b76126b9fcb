"""The one registry of engine names: ``native`` and ``fmu``.

Every command, study file and module that takes an engine name checks it
against :data:`ENGINES` and turns it into an engine with :func:`get_engine`.
The engines themselves are imported only when one is asked for, so this
module is cheap to import (the CLI's parsers list :data:`ENGINES`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Protocol

from ..errors import RthsInputError
from .native import NativeEngine  # lazy: numba compiles the kernels on first use

if TYPE_CHECKING:
    import numpy as np

    from .jobs import Job
    from .native import RawRun
    from .system import System

#: The numba-compiled kernels in one loop (:class:`rths.simulation.native.NativeEngine`).
NATIVE = "native"
#: The FMI co-simulation of the three FMUs (:class:`rths.fmi.engine.FmuEngine`).
FMU = "fmu"
#: Every engine name, the default first.
ENGINES = (NATIVE, FMU)

__all__ = ["ENGINES", "FMU", "NATIVE", "Engine", "check_engine", "get_engine"]


class Engine(Protocol):
    """What runs a :class:`~rths.simulation.system.System`: one run, or many as jobs.

    Every engine answers each of these for itself; no caller asks what an
    engine is (its name, its FMUs) to decide how to use it.
    """

    name: str

    def run(
        self,
        system: System,
        x_exact: np.ndarray | None = None,
        record: bool = False,
        limit: float = math.inf,
    ) -> RawRun:
        """One run: its summary (and histories when ``record``)."""
        ...

    def exact_engine(self) -> Engine:
        """The engine of the exact (zero-delay, reference) run (often ``self``)."""
        ...

    def elastic_engine(self) -> Engine:
        """The engine of the elastic run that resolves a strength ratio (often ``self``)."""
        ...

    def pool_lanes(self, lanes: int | None = None) -> int:
        """How many runs :meth:`iter_jobs` makes at once with ``lanes`` asked (None:
        the engine's default); 1: one after another."""
        ...

    def iter_jobs(
        self, next_job: Callable[[], Job | None], outbox: list, lanes: int | None = None
    ) -> Iterator:
        """The engine's pool: every job ``next_job()`` gives (until None) is run and
        its ``done`` called; yields what the ``done`` calls put in ``outbox``."""
        ...

    def run_jobs(self, next_job: Callable[[], Job | None], lanes: int | None = None) -> None:
        """:meth:`iter_jobs` to its end."""
        ...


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
