"""Study tasks through the lane pool: many tasks' searches keep L lanes busy.

With ``engine = "fmu"`` and ``lanes = L > 1`` (the study file, or ``--lanes``
of ``rths study`` / ``rths reproduce``), a study's tasks run through one set
of lane FMUs (:class:`rths.fmi.lanes.LaneCosim`) as a *lane pool*: every run
a task makes (its exact run, the critical-delay search's runs, the probes) is
a job for the pool, and a lane whose run ended restarts at once with the next
job of any task (``restart_<l>``), so the L lanes stay busy whatever the
record lengths and however many runs each search needs.

Each task still runs :func:`rths.batch.tasks.run_task`, unchanged (its rows,
error rows and ``elapsed_s`` are today's), in a thread of its own whose
engine (:class:`_LaneClient`) hands every run to this process's pool and
waits for its summary; the pool runs in the calling thread, and only one
thread runs Python at a time (the others wait for their runs), so the
threads are a way of writing a task's search as plain code, not parallelism.
At most about L tasks are in flight, each keeping summaries only; a task's
rows are yielded (and committed by the study) as soon as its last run ends.

Tasks the lane FMUs cannot run fall back to the single-system FMU engine, one
after another in this process: the servo-hydraulic actuator (its plant needs
the specimen's force, which lanes do not carry) and user FMUs. Tasks with
different time steps run in successive pool passes, one per dt.

Results are identical to the single-system FMU engine and to the native
engine, bit for bit (the lanes run the same kernels in the same order).
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np

from ..errors import RthsInputError
from ..simulation.engine import SUMMARY_FIELDS, RawRun
from . import tasks as _tasks
from .study import Task

__all__ = [
    "DEFAULT_FMU_LANES",
    "lane_capable",
    "lane_preflight",
    "resolve_lanes",
    "run_tasks_lanes",
]

#: ``lanes`` of an ``engine = "fmu"`` study that does not say (1 for the native
#: engine, which has no lanes).
DEFAULT_FMU_LANES = 64

#: Tasks in flight beyond L, so that a lane rarely waits for a task to start.
_SPARE_TASKS = 2


def lane_capable(task: Task) -> bool:
    """Whether the lane FMUs can run ``task`` (no servo-hydraulic plant, no user FMUs)."""
    return not task.fmus and task.actuator.model != "servo-hydraulic"


def lane_preflight(lanes: int) -> None:
    """Build (or find) the lane FMUs and make one tiny pool run, before any task starts.

    Raises
    ------
    RthsInputError
        The lane FMUs cannot be built, loaded or run.
    """
    from ..fmi.lanes import LaneEngine  # lazy: fmpy only with FMUs
    from ..physics.actuators import Actuator
    from ..simulation.run import Specimen, Structure, prepare

    try:
        ag = np.sin(np.linspace(0.0, 6.0, 64))
        p = prepare(ag, 0.01, Structure(1.0), Specimen("none", yield_displacement=1e-3), "CR")
        LaneEngine(lanes).run_many([p.system.with_actuator(Actuator(0.015))])
    except Exception as exc:
        why = str(exc) if isinstance(exc, RthsInputError) else f"{type(exc).__name__}: {exc}"
        raise RthsInputError(
            f"the fmu engine cannot run with {lanes} lanes: {why}; use --lanes 1 or --engine native"
        ) from None


class _Abort(BaseException):
    """Ends a task's thread when the pool stops (not an Exception: run_task lets it through)."""


class _Ticket:
    """One run a task's thread waits for."""

    __slots__ = ("event", "hub", "result", "error")

    def __init__(self, hub):
        self.event = threading.Event()
        self.hub = hub
        self.result = None
        self.error: BaseException | None = None

    def done(self, summary, history=None) -> None:
        """Called by the pool (this process's thread) when the run ended."""
        with self.hub.cond:
            self.hub.tickets.discard(self)
            self.hub.computing += 1  # the task's thread runs Python again
        self.result = (summary, history)
        self.event.set()

    def fail(self, error: BaseException) -> None:
        with self.hub.cond:
            self.hub.tickets.discard(self)
            self.hub.computing += 1
        self.error = error
        self.event.set()


class _Hub:
    """What the pool and the tasks' threads share (one lock, one condition)."""

    def __init__(self):
        self.cond = threading.Condition()
        self.requests: deque = deque()  # (LaneJob) submitted, not yet in a lane
        self.tickets: set[_Ticket] = set()  # submitted, not yet done
        self.computing = 0  # task threads running Python (not waiting for a run)
        self.active = 0  # task threads alive


class _LaneClient:
    """The engine a task's thread sees: each run is a job for the lane pool."""

    name = "fmu"

    def __init__(self, hub: _Hub):
        self.hub = hub

    def run(
        self,
        system,
        x_exact: np.ndarray | None = None,
        record: bool = False,
        limit: float = math.inf,
    ) -> RawRun:
        from ..fmi.lanes import LaneJob

        if system.ground_acceleration is None:
            raise RthsInputError("the system has no ground motion to run")
        hub = self.hub
        ticket = _Ticket(hub)
        job = LaneJob(system, x_exact, float(limit), ticket.done, bool(record))
        with hub.cond:
            hub.requests.append((job, ticket))
            hub.tickets.add(ticket)
            hub.computing -= 1
            hub.cond.notify_all()
        ticket.event.wait()
        if ticket.error is not None:
            raise ticket.error
        summary, history = ticket.result
        summary = {name: summary[name] for name in SUMMARY_FIELDS}
        # the exact run's x history (what a prepared run keeps); other rows are not kept
        return RawRun(summary, None if history is None else history[np.newaxis, :])


def _work(hub: _Hub, client: _LaneClient, task: Task, outbox: list) -> None:
    """A task's thread: :func:`run_task` with the lane client as its fmu engine."""
    _tasks._engines.by_name = {task.engine: client}
    rows = None
    try:
        rows = _tasks.run_task(task)
    except _Abort:
        pass
    finally:
        with hub.cond:
            if rows is not None:
                outbox.append((task, rows))
            hub.computing -= 1
            hub.active -= 1
            hub.cond.notify_all()


def _pass(cosim, tasks: Sequence[Task], lanes: int) -> Iterator[tuple[Task, list[dict[str, Any]]]]:
    """One pool pass over tasks of one dt; yields (task, rows) as tasks finish."""
    hub = _Hub()
    client = _LaneClient(hub)
    todo = deque(tasks)
    outbox: list = []
    threads: list[threading.Thread] = []
    max_active = lanes + _SPARE_TASKS

    def next_job():
        with hub.cond:
            while True:
                if hub.requests:
                    job, _ = hub.requests.popleft()
                    return job
                if todo and hub.active < max_active:
                    hub.active += 1
                    hub.computing += 1
                    t = threading.Thread(
                        target=_work, args=(hub, client, todo.popleft(), outbox), daemon=True
                    )
                    threads.append(t)
                    t.start()
                    continue
                if hub.computing == 0:
                    return None
                hub.cond.wait()

    def stop(error: BaseException) -> None:
        with hub.cond:
            pending = list(hub.tickets)
            hub.requests.clear()
        for ticket in pending:
            ticket.fail(error)

    try:
        yield from cosim.iter_jobs(next_job, outbox)
    except Exception as exc:
        # the lane FMUs failed (every lane with them): the tasks in flight get error
        # rows naming it (run_task's own), the others run in the next pass
        stop(exc)
        for t in threads:
            t.join()
        while outbox:
            yield outbox.pop(0)
        if todo:
            yield from _pass(cosim, list(todo), lanes)
        return
    except BaseException:
        stop(_Abort())
        raise
    finally:
        for t in threads:
            if t.is_alive():
                stop(_Abort())
                t.join(timeout=5)
    while outbox:
        yield outbox.pop(0)


def run_tasks_lanes(
    tasks: Sequence[Task], lanes: int
) -> Iterator[tuple[Task, list[dict[str, Any]]]]:
    """Run ``tasks`` (engine ``fmu``) through a pool of ``lanes`` lanes; yield (task, rows).

    Tasks the lanes cannot run (:func:`lane_capable`) run afterwards on the
    single-system FMU engine, one after another. Rows are those of
    :func:`rths.batch.tasks.run_task` for the same task, bit for bit.
    """
    from ..fmi.lanes import get_lane_system  # lazy: fmpy only with FMUs

    capable = [t for t in tasks if lane_capable(t)]
    by_dt: dict[float, list[Task]] = {}
    for t in capable:
        by_dt.setdefault(t.dt, []).append(t)
    for group in by_dt.values():
        # a task has one run in flight at a time: more lanes than tasks would idle
        # (and every lane costs its share of each FMI call)
        n = min(lanes, len(group))
        yield from _pass(get_lane_system(n), group, n)
    for t in tasks:
        if not lane_capable(t):
            yield t, _tasks.run_task(t)


def resolve_lanes(study_lanes: int | None, option: int | None, engine: str) -> int:
    """The lanes a study runs with: ``--lanes``, else the study's ``lanes``, else the default.

    The default is :data:`DEFAULT_FMU_LANES` on the ``fmu`` engine and 1 (no lanes)
    on the native engine.

    Raises
    ------
    RthsInputError
        ``--lanes`` not a whole number >= 1, or > 1 with the native engine.
    """
    if option is not None:
        if isinstance(option, bool) or not isinstance(option, int) or option < 1:
            raise RthsInputError(f"--lanes must be a whole number >= 1, got {option!r}")
        if option > 1 and engine != "fmu":
            raise RthsInputError(
                f"--lanes {option}: lanes run the FMU engine; use --engine fmu (or --lanes 1)"
            )
        return option
    if engine != "fmu":
        return 1
    return DEFAULT_FMU_LANES if study_lanes is None else study_lanes
