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
At most L + 2 tasks are in flight, each keeping summaries only; a task's
rows are yielded (and committed by the study) as soon as its last run ends.
Runs are queued longest record first, and each task's client speculates the
next delays of its bracketing grid and its probes (:class:`_LaneClient`), so
that the longest searches, which make the batch's critical path, do not run
their grid one delay after another.

Tasks the lane FMUs cannot run fall back to the single-system FMU engine, one
after another in this process: the servo-hydraulic actuator (its plant needs
the specimen's force, which lanes do not carry) and user FMUs. Tasks with
different time steps run in successive pool passes, one per dt.

Results are identical to the single-system FMU engine and to the native
engine, bit for bit (the lanes run the same kernels in the same order).
"""

from __future__ import annotations

import heapq
import itertools
import math
import threading
import time
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import replace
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


#: How long a free lane waits for a task thread that is about to ask for a run [s]
#: before it takes speculative work (or idles): all lanes wait meanwhile.
_PATIENCE_S = 0.002

_QUEUED, _RUNNING, _FINISHED = range(3)


class _Ticket:
    """One run: submitted by a task's thread (or speculatively by its client)."""

    __slots__ = ("hub", "event", "result", "error", "state", "waiter", "job")

    def __init__(self, hub, job=None):
        self.hub = hub
        self.event = threading.Event()
        self.result = None
        self.error: BaseException | None = None
        self.state = _QUEUED
        self.waiter = False  # a thread waits for it (it then counts as not computing)
        self.job = job

    def done(self, summary, history=None) -> None:
        """Called by the pool (this process's thread) when the run ended."""
        self.result = (summary, history)
        self._finish()

    def fail(self, error: BaseException) -> None:
        self.error = error
        self._finish()

    def _finish(self) -> None:
        hub = self.hub
        with hub.cond:
            if self.state == _FINISHED:
                return
            self.state = _FINISHED
            hub.tickets.discard(self)
            if self.waiter:
                hub.computing += 1  # the task's thread runs Python again
            # job.done is this ticket's method: drop the cycle, so that the run's
            # system and motion are freed now rather than by a later gc pass
            self.job = None
        self.event.set()


class _Hub:
    """What the pool and the tasks' threads share (one lock, one condition)."""

    def __init__(self):
        self.cond = threading.Condition()
        # tickets not yet in a lane, longest runs first: (-priority, order, ticket)
        self.queue: list = []
        self.order = itertools.count()
        self.tickets: set[_Ticket] = set()  # not finished
        self.computing = 0  # task threads running Python (not waiting for a run)
        self.active = 0  # task threads alive

    def push(self, ticket, speculative: bool) -> None:
        """Queue ``ticket``: the longest records first (they make a batch's critical
        path), a speculative run as if its record were half as long."""
        n = len(ticket.job.system.ground_acceleration)
        priority = n / 2 if speculative else n
        heapq.heappush(self.queue, (-priority, next(self.order), ticket))

    def take(self):
        """The next queued ticket (skipping those already dispatched or dropped)."""
        queue = self.queue
        while queue:
            ticket = heapq.heappop(queue)[2]
            if ticket.state == _QUEUED:
                ticket.state = _RUNNING
                return ticket
        return None


class _LaneClient:
    """The engine a task's thread sees: each run is a job for the lane pool.

    It also speculates: when it is asked for a delay of the search's bracketing
    grid, it queues the grid's next delays and the probe delays as
    *speculative* runs, which a lane takes only when no task is waiting for a
    run of a record more than half as long (the longest records make a
    batch's critical path: their grids run in parallel early). When
    the search then asks for one of them, its summary is already there (or on
    its way). The search asks the same delays in the same order whatever ran
    them, so the results are the same (and ``n_runs`` counts the delays the
    search asked, as before); a speculative run the search never asks for is
    lane time spent for nothing (a third more lane-steps on a 44-record study,
    for a third fewer steps of the whole pool).
    """

    name = "fmu"

    def __init__(self, hub: _Hub, task: Task):
        from ..simulation.criticaldelay import DEFAULT_GRID

        self.hub = hub
        search = task.search
        grid = search.grid or DEFAULT_GRID
        self.grid = sorted({g for g in grid if 0.0 < g < search.max_delay} | {search.max_delay})
        self.probes = list(search.probe_delays)
        self.memo: dict = {}  # key -> ticket, speculative runs not yet asked for
        self.seen: set = set()  # keys asked or speculated

    def run(
        self,
        system,
        x_exact: np.ndarray | None = None,
        record: bool = False,
        limit: float = math.inf,
    ) -> RawRun:
        if system.ground_acceleration is None:
            raise RthsInputError("the system has no ground motion to run")
        hub = self.hub
        key = None if record or x_exact is None else (system.actuator, float(limit), id(x_exact))
        with hub.cond:
            ticket = self.memo.pop(key, None) if key is not None else None
            if ticket is None:
                ticket = self._ticket(system, x_exact, limit, record)
            if ticket.state != _FINISHED:
                ticket.waiter = True
                hub.computing -= 1
                if ticket.state == _QUEUED:
                    hub.push(ticket, False)  # (a speculative one: now wanted)
                hub.cond.notify_all()
            if key is not None:
                self.seen.add(key)
                self._speculate(system, x_exact, limit)
        ticket.event.wait()
        if ticket.error is not None:
            raise ticket.error
        summary, history = ticket.result
        summary = {name: summary[name] for name in SUMMARY_FIELDS}
        # the exact run's x history (what a prepared run keeps); other rows are not kept
        return RawRun(summary, None if history is None else history[np.newaxis, :])

    def _ticket(self, system, x_exact, limit, record) -> _Ticket:
        from ..fmi.lanes import LaneJob

        ticket = _Ticket(self.hub)
        ticket.job = LaneJob(system, x_exact, float(limit), ticket.done, bool(record))
        self.hub.tickets.add(ticket)
        return ticket

    def _speculate(self, system, x_exact, limit) -> None:
        """Queue the grid delays after this one and the probes, not yet asked (lock held)."""
        delay = system.actuator.delay
        later = [g for g in self.grid if g > delay] if delay in self.grid else []
        for d in later + self.probes:
            actuator = replace(system.actuator, delay=d)
            key = (actuator, float(limit), id(x_exact))
            if key in self.seen:
                continue
            self.seen.add(key)
            ticket = self._ticket(system.with_actuator(actuator), x_exact, limit, False)
            self.memo[key] = ticket
            self.hub.push(ticket, True)

    def close(self) -> None:
        """The task ended: its speculative runs not yet started are dropped."""
        with self.hub.cond:
            for ticket in self.memo.values():
                if ticket.state == _QUEUED:
                    ticket.state = _FINISHED
                    ticket.job = None  # what stays in the queue until popped: no motion
                    self.hub.tickets.discard(ticket)
            self.memo.clear()
            queue = self.hub.queue
            live = [entry for entry in queue if entry[2].state == _QUEUED]
            if len(live) < len(queue) // 2:
                # dropped runs left in the queue by finished tasks: the queue stays
                # as long as the runs in flight, not the batch
                queue[:] = live
                heapq.heapify(queue)


def _work(hub: _Hub, task: Task, outbox: list) -> None:
    """A task's thread: :func:`run_task` with a lane client as its fmu engine."""
    client = _LaneClient(hub, task)
    _tasks._engines.by_name = {task.engine: client}
    rows = None
    try:
        rows = _tasks.run_task(task)
    except _Abort:
        pass
    finally:
        client.close()
        with hub.cond:
            if rows is not None:
                outbox.append((task, rows))
            hub.computing -= 1
            hub.active -= 1
            hub.cond.notify_all()


def _pass(cosim, tasks: Sequence[Task], lanes: int) -> Iterator[tuple[Task, list[dict[str, Any]]]]:
    """One pool pass over tasks of one dt; yields (task, rows) as tasks finish."""
    hub = _Hub()
    todo = deque(tasks)
    outbox: list = []
    threads: list[threading.Thread] = []
    max_active = lanes + _SPARE_TASKS

    def start_tasks() -> None:
        # a finished task's thread is dropped: memory stays flat as the batch grows
        threads[:] = [t for t in threads if t.is_alive()]
        while todo and hub.active < max_active:
            hub.active += 1
            hub.computing += 1
            t = threading.Thread(target=_work, args=(hub, todo.popleft(), outbox), daemon=True)
            threads.append(t)
            t.start()

    def next_job():
        with hub.cond:
            start_tasks()
            deadline = None
            while True:
                ticket = hub.take()
                if ticket is not None:
                    return ticket.job
                if hub.computing == 0:
                    return None
                # a task's thread is about to ask (it was just told a summary): wait a
                # little, all lanes with this one, rather than idle a lane for a run
                now = time.perf_counter()
                if deadline is None:
                    deadline = now + _PATIENCE_S
                elif now >= deadline:
                    return None
                hub.cond.wait(deadline - now)

    def stop(error: BaseException) -> None:
        with hub.cond:
            pending = list(hub.tickets)
            hub.queue.clear()
        for ticket in pending:
            ticket.fail(error)

    # every lane starts with a task's first run: wait for the first requests
    with hub.cond:
        start_tasks()
        while hub.computing and len(hub.queue) < lanes:
            hub.cond.wait()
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
