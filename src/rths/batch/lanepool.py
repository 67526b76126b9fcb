"""Study tasks through the lane pool: many tasks' searches keep L lanes busy.

With ``engine = "fmu"`` and ``lanes = L > 1`` (the study file, or ``--lanes``
of ``rths study`` / ``rths reproduce``), a study's tasks run through one set
of lane FMUs (:class:`rths.fmi.lanemaster.LaneCosim`) as a *lane pool*: every run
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

With ``workers`` W > 1 (``--workers``) and more tasks than one pool of L
lanes holds, up to W worker processes run a lane pool each
(:func:`lane_plan`), fed tasks longest record first as they finish
theirs, at most lanes + 2 in flight each; each task's rows come back to the
calling process, which commits them (:func:`_lane_processes`).

Tasks the lane FMUs cannot run (user FMUs) fall back to the single-system FMU
engine, one after another in this process (on W processes when W > 1). Tasks with
different time steps run in successive pool passes, one per dt.

Results are identical to the single-system FMU engine and to the native
engine, bit for bit (the lanes run the same kernels in the same order).
"""

from __future__ import annotations

import contextlib
import itertools
import math
import multiprocessing
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import DEFAULT_FMU_LANES, LANES_WHY, MAX_LANES, RthsInputError, require_count
from ..simulation.jobs import Job, JobQueue, drain, run_one_by_one
from ..simulation.native import SUMMARY_FIELDS, RawRun
from . import tasks as _tasks
from .study import Task

__all__ = [
    "DEFAULT_FMU_LANES",
    "lane_capable",
    "lane_plan",
    "lane_preflight",
    "resolve_lanes",
    "run_tasks_lanes",
]

#: Tasks in flight beyond L, so that a lane rarely waits for a task to start.
_SPARE_TASKS = 2


def lane_capable(task: Task) -> bool:
    """Whether the lane FMUs can run ``task`` (rths's own FMUs: no user FMUs)."""
    return not task.fmus


def lane_preflight(lanes: int, run: bool = True) -> None:
    """Build (or find) the lane FMUs and make one tiny pool run, before any task starts.

    Parameters
    ----------
    lanes : int
        L of the lane FMUs.
    run : bool
        Make the tiny run (which also compiles the lane loops in this process,
        a few seconds). False only builds the FMUs: for a parent whose lane
        worker processes make the run themselves (:func:`run_tasks_lanes`).

    Raises
    ------
    RthsInputError
        The lane FMUs cannot be built, loaded or run.
    """
    from ..fmi.engine import FmuEngine  # lazy: the FMI master only with FMUs
    from ..fmi.lanefmus import ensure_lane_fmus
    from ..physics.actuators import Actuator
    from ..simulation.run import Specimen, Structure, prepare

    try:
        if not run:
            ensure_lane_fmus(lanes)
            return
        ag = np.sin(np.linspace(0.0, 6.0, 64))
        p = prepare(ag, 0.01, Structure(1.0), Specimen("none", yield_displacement=1e-3), "CR")
        jobs = iter([Job(p.system.with_actuator(Actuator(0.015)), None, math.inf, _ignore)])
        FmuEngine().run_jobs(lambda: next(jobs, None), lanes)
    except Exception as exc:
        why = str(exc) if isinstance(exc, RthsInputError) else f"{type(exc).__name__}: {exc}"
        raise RthsInputError(
            f"the fmu engine cannot run with {lanes} lanes: {why}; use --lanes 1 or --engine native"
        ) from None


def _ignore(*_) -> None:
    """The ``done`` of a run whose summary nobody needs (the preflight's)."""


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
            if self.state == _RUNNING:
                hub.running -= 1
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

    def __init__(self, cond: threading.Condition | None = None):
        self.cond = threading.Condition() if cond is None else cond
        # tickets not yet in a lane, longest runs first
        self.queue = JobQueue()
        self.tickets: set[_Ticket] = set()  # not finished
        self.computing = 0  # task threads running Python (not waiting for a run)
        self.active = 0  # task threads alive
        self.running = 0  # tickets in a lane: 0 when every lane is idle

    def push(self, ticket, speculative: bool) -> None:
        """Queue ``ticket``: the longest records first (they make a batch's critical
        path), a speculative run as if its record were half as long."""
        n = len(ticket.job.system.ground_acceleration)
        self.queue.push(ticket, n / 2 if speculative else n)

    def take(self):
        """The next queued ticket (skipping those already dispatched or dropped)."""
        while (ticket := self.queue.pop()) is not None:
            if ticket.state == _QUEUED:
                ticket.state = _RUNNING
                self.running += 1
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
    lane time spent for nothing (a third more lane-steps on a 44-component study,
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
        # a recorded run's rows x, x_m (what an exact run and a J1 run read); no others
        return RawRun(summary, history)

    # the rest of the Engine protocol: the task's exact and elastic runs, and any
    # pool it asks for, are this client's runs too
    def exact_engine(self) -> _LaneClient:
        return self

    def elastic_engine(self) -> _LaneClient:
        return self

    def pool_lanes(self, lanes: int | None = None) -> int:
        return 1  # a task's runs wait for one another; the lanes are the hub's

    def iter_jobs(self, next_job, outbox: list, lanes: int | None = None) -> Iterator:
        return run_one_by_one(self, next_job, outbox)

    def run_jobs(self, next_job, lanes: int | None = None) -> None:
        drain(self.iter_jobs(next_job, []))

    def _ticket(self, system, x_exact, limit, record) -> _Ticket:
        ticket = _Ticket(self.hub)
        ticket.job = Job(system, x_exact, float(limit), ticket.done, bool(record))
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
            if sum(ticket.state == _QUEUED for ticket in queue) < len(queue) // 2:
                # dropped runs left in the queue by finished tasks: the queue stays
                # as long as the runs in flight, not the batch
                queue.retain(lambda ticket: ticket.state == _QUEUED)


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


class _Feed:
    """The tasks of one pool pass: all known at once, or streamed in by another thread.

    ``closed`` says that no task will be added; the pass ends when its feed is
    closed and empty and every task it took has ended. ``cond`` is the pass's
    :class:`_Hub` condition, which a streaming thread notifies when it adds a task.
    """

    def __init__(
        self,
        tasks: Sequence[Task] = (),
        closed: bool = True,
        cond: threading.Condition | None = None,
    ):
        self.tasks: deque[Task] = deque(tasks)
        self.closed = closed
        self.cond = threading.Condition() if cond is None else cond

    def exhausted(self) -> bool:
        """No task now and none to come (lock held)."""
        return self.closed and not self.tasks


def _pass(feed: _Feed, lanes: int) -> Iterator[tuple[Task, list[dict[str, Any]]]]:
    """One pass of the fmu engine's pool of ``lanes`` lanes over the tasks of ``feed``
    (one dt); yields (task, rows) as tasks finish."""
    from ..fmi.engine import FmuEngine  # lazy: the FMI master only with FMUs

    hub = _Hub(feed.cond)
    outbox: list = []
    threads: list[threading.Thread] = []
    max_active = lanes + _SPARE_TASKS

    def start_tasks() -> None:
        # a finished task's thread is dropped: memory stays flat as the batch grows
        threads[:] = [t for t in threads if t.is_alive()]
        while feed.tasks and hub.active < max_active:
            hub.active += 1
            hub.computing += 1
            t = threading.Thread(
                target=_work, args=(hub, feed.tasks.popleft(), outbox), daemon=True
            )
            threads.append(t)
            t.start()

    def next_job():
        with hub.cond:
            deadline = None
            while True:
                start_tasks()
                ticket = hub.take()
                if ticket is not None:
                    return ticket.job
                if hub.running == 0:
                    # every lane is idle: None now would end the pass, so wait for
                    # work unless none can come (a task's thread between two runs,
                    # a task still to arrive in the feed)
                    if hub.active == 0 and feed.exhausted():
                        return None
                    hub.cond.wait(0.1)
                    continue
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

    # every lane starts with a task's first run: wait for the first requests (and,
    # from a stream, for the tasks to fill the lanes)
    with hub.cond:
        while True:
            start_tasks()
            if len(hub.queue) >= lanes:
                break
            # nobody computing: every task started has asked for its run
            if not hub.computing and (feed.exhausted() or hub.active >= max_active):
                break
            hub.cond.wait(0.1)
    try:
        yield from FmuEngine().iter_jobs(next_job, outbox, lanes)
    except Exception as exc:
        # the lane FMUs failed (every lane with them): the tasks in flight get error
        # rows naming it (run_task's own), the others run in the next pass
        stop(exc)
        for t in threads:
            t.join()
        while outbox:
            yield outbox.pop(0)
        with hub.cond:
            more = not feed.exhausted()
        if more:
            yield from _pass(feed, lanes)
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
    tasks: Sequence[Task], lanes: int, workers: int = 1, shrink: bool = True
) -> Iterator[tuple[Task, list[dict[str, Any]]]]:
    """Run ``tasks`` (engine ``fmu``) through lane pools of ``lanes`` lanes; yield (task, rows).

    With ``workers`` W = 1, or tasks that fit in one pool, the pool runs in this
    process. Otherwise up to W worker processes run a pool each
    (:func:`lane_plan`), fed tasks as they finish theirs, longest records
    first; the rows come back to this process as each task ends.

    The pool in this process has min(``lanes``, tasks of its pass) lanes, or
    ``lanes`` whatever the tasks when not ``shrink`` (a Dask worker's batches,
    :mod:`rths.batch.cluster`: one pool size, so one lane FMU build and one
    compilation per process, whatever a batch holds).

    Tasks the lanes cannot run (:func:`lane_capable`) run afterwards on the
    single-system FMU engine, one after another (on W worker processes when
    W > 1). Rows are those of :func:`rths.batch.tasks.run_task` for the same
    task, bit for bit, whatever W.

    Raises
    ------
    RthsInputError
        Every worker process died (or failed) while tasks were left to run: the
        tasks that were in a dead process got error rows, the others none.
    """
    capable = [t for t in tasks if lane_capable(t)]
    others = [t for t in tasks if not lane_capable(t)]
    procs, _ = lane_plan(lanes, len(capable), workers)
    if procs > 1:
        yield from _lane_processes(capable, lanes, procs)
    else:
        by_dt: dict[float, list[Task]] = {}
        for t in capable:
            by_dt.setdefault(t.dt, []).append(t)
        for group in by_dt.values():
            # a task has one run in flight at a time: more lanes than tasks would idle
            # (and every lane costs its share of each FMI call)
            n = min(lanes, len(group)) if shrink else lanes
            yield from _pass(_Feed(group), n)
    if workers > 1 and len(others) > 1:
        from .local import _pool

        yield from _pool(others, "fmu", min(workers, len(others)))
    else:
        for t in others:
            yield t, _tasks.run_task(t)


def lane_plan(lanes: int, n_tasks: int, workers: int) -> tuple[int, int]:
    """How ``n_tasks`` lane tasks run on ``workers`` processes: (processes, lanes of each pool).

    As many processes as the tasks fill pools of ``lanes`` lanes (⌈n_tasks /
    lanes⌉), at most ``workers``; each pool has ``lanes`` lanes, or its share of
    the tasks when that is smaller (a search has one run in flight at a time,
    so more lanes than tasks would idle, and every lane costs its share of each
    FMI call).

    Tasks that fit in one pool stay in one process: the pool then runs every
    task at once, and the batch lasts as long as its longest search's runs in
    a row whatever the processes; a second pool would not shorten that (its
    steps cost about as much: an FMI call's fixed cost dominates a lane's) but
    would double the fixed cost of every step (44 far-field tasks, L = 64: 2
    processes used twice the CPU time of one, and were slower on 2 shared cores).
    """
    procs = max(1, min(workers, -(-n_tasks // lanes)))
    return procs, max(1, min(lanes, -(-n_tasks // procs)))


# --------------------------------------------------------------------------
# Several lane pools: one per worker process
# --------------------------------------------------------------------------
#: Called in each lane worker process as ``hook(wid, sent)`` as each pool pass
#: starts and after each task's rows were sent (``sent``: the tasks sent so far),
#: when not None; passed to the processes at their start, so it must pickle (a
#: module-level function). rths sets none; the tests use it to kill a worker.
_worker_hook: Callable[[int, int], None] | None = None

#: How long a finished lane worker process may take to exit before it is killed [s].
_JOIN_S = 10.0


def _record_seconds(tasks: Sequence[Task]) -> dict[str, float]:
    """Each motion's duration [s] (0 when it cannot be loaded: its task fails anyway).

    Loaded once per motion and not kept: for the order in which tasks start.
    """
    from ..motions import load_motion

    seconds: dict[str, float] = {}
    for t in tasks:
        spec = t.motion.spec
        if spec not in seconds:
            try:
                seconds[spec] = float(load_motion(spec).duration)
            except Exception:  # the task reports it in its rows
                seconds[spec] = 0.0
    return seconds


class _Proc:
    """The parent's view of one lane worker process."""

    def __init__(self, ctx, wid: int, warm: int):
        rows_in, rows_out = ctx.Pipe(duplex=False)
        tasks_in, tasks_out = ctx.Pipe(duplex=False)
        self.wid = wid
        self.process = ctx.Process(
            target=_lane_worker,
            args=(wid, warm, tasks_in, rows_out, os.getpid(), _worker_hook),
            name=f"rths-lanes-{wid}",
            daemon=True,
        )
        self.process.start()
        # the parent keeps only its ends: the worker's exit is an end-of-file here
        rows_out.close()
        tasks_in.close()
        self.rows = rows_in
        self.tasks = tasks_out
        self.inflight: dict[int, Task] = {}  # key -> task sent, rows not yet back
        self.group: int | None = None  # the pass (dt group) its tasks go to
        self.ended = False  # told that no task will come
        self.failure: str | None = None  # what the worker reported before it ended

    def send(self, message) -> None:
        # a dead worker's pipe is broken: its end-of-file says so to the loop
        with contextlib.suppress(OSError):
            self.tasks.send(message)

    def kill(self) -> None:
        with contextlib.suppress(Exception):
            self.process.kill()
        with contextlib.suppress(Exception):
            self.process.join(timeout=5)


def _lane_processes(
    tasks: Sequence[Task], lanes: int, procs: int
) -> Iterator[tuple[Task, list[dict[str, Any]]]]:
    """Run lane ``tasks`` on ``procs`` worker processes, a lane pool each; yield (task, rows).

    The tasks of each dt (one pool pass each) are sent longest record first,
    dealt in turn to the processes at the start and then to whichever process
    finished a task, so that each keeps its pool's lanes + :data:`_SPARE_TASKS`
    tasks, no more, in flight until the end. A process that dies takes its
    tasks in flight with it: they get error rows, the others go to the
    processes left.
    """
    from multiprocessing.connection import wait as wait_ready

    seconds = _record_seconds(tasks)
    by_dt: dict[float, list[Task]] = {}
    for t in tasks:
        by_dt.setdefault(t.dt, []).append(t)
    groups = [
        sorted(g, key=lambda t: -seconds[t.motion.spec] / t.dt)  # stable: task order
        for g in by_dt.values()
    ]
    pool_lanes = [lane_plan(lanes, len(g), procs)[1] for g in groups]
    queue = deque((gi, t) for gi, g in enumerate(groups) for t in g)
    keys = itertools.count()
    ctx = multiprocessing.get_context("spawn")
    workers: list[_Proc] = []
    live: dict[Any, _Proc] = {}
    failures: list[str] = []
    finished = False
    try:
        for wid in range(procs):
            w = _Proc(ctx, wid, pool_lanes[0])
            workers.append(w)
            live[w.rows] = w
        # each process loads its FMUs and compiles its lane loops (at the same time):
        # one that cannot is one clear error before any task is sent
        for w in workers:
            try:
                message = w.rows.recv()
            except (EOFError, OSError):
                w.process.join(timeout=_JOIN_S)
                raise RthsInputError(
                    f"the fmu engine cannot run with {pool_lanes[0]} lanes: its lane worker "
                    f"process {w.process.pid} died as it started (exit code "
                    f"{w.process.exitcode}); use --workers 1, --lanes 1 or --engine native"
                ) from None
            if message[0] != "ready":
                raise RthsInputError(f"{message[1]} (in lane worker process {w.process.pid})")

        def feed() -> None:
            # one task per process in turn: the longest records are shared out
            moved = True
            while queue and moved:
                moved = False
                for w in list(live.values()):
                    if not queue:
                        break
                    gi, task = queue[0]
                    if len(w.inflight) >= pool_lanes[gi] + _SPARE_TASKS:
                        continue
                    queue.popleft()
                    if w.group != gi:
                        if w.group is not None:
                            w.send(("close",))
                        w.send(("pass", pool_lanes[gi]))
                        w.group = gi
                    key = next(keys)
                    w.inflight[key] = task
                    w.send(("task", key, task))
                    moved = True
            if not queue:
                for w in live.values():
                    if not w.ended:
                        w.ended = True
                        w.send(None)

        def dead(w: _Proc) -> Iterator[tuple[Task, list[dict[str, Any]]]]:
            del live[w.rows]
            w.process.join(timeout=_JOIN_S)
            if not w.inflight:
                return
            why = w.failure or (
                f"the fmu engine's lane worker process {w.process.pid} died "
                f"(exit code {w.process.exitcode})"
            )
            failures.append(why)
            for key in sorted(w.inflight):
                task = w.inflight[key]
                yield task, _tasks.error_rows(task, f"{why} while this task ran in it")
            w.inflight.clear()

        feed()
        while live and (queue or any(w.inflight for w in live.values())):
            for conn in wait_ready(list(live)):
                w = live[conn]
                try:
                    message = conn.recv()
                except (EOFError, OSError):
                    yield from dead(w)
                    continue
                if message[0] == "rows":
                    _, key, rows = message
                    yield w.inflight.pop(key), rows
                elif message[0] == "failed":
                    w.failure = f"the fmu engine's lane worker process failed: {message[1]}"
            feed()
        if queue:
            raise RthsInputError(
                f"the fmu engine's lane worker processes ended with {len(queue)} task(s) "
                f"left to run ({'; '.join(failures) or 'no reason given'}); the finished "
                "tasks are kept: run the study again to resume, or use --workers 1"
            )
        finished = True
    finally:
        for w in workers:
            if finished:
                w.process.join(timeout=_JOIN_S)
            w.kill()  # (no-op once it exited)
            for conn in (w.rows, w.tasks):
                with contextlib.suppress(Exception):
                    conn.close()


def _lane_worker(
    wid: int,
    warm_lanes: int,
    tasks_conn,
    rows_conn,
    parent_pid: int,
    hook: Callable[[int, int], None] | None = None,
) -> None:
    """A lane worker process: run the tasks the parent sends through this process's pools.

    It first makes a tiny run with ``warm_lanes`` lanes (:func:`lane_preflight`:
    FMUs loaded, lane loops compiled) and says ``("ready",)`` (or ``("failed",
    message)`` and exits). Messages from the parent: ``("pass", L)`` starts a pool pass of L lanes,
    ``("task", key, task)`` adds a task to the last pass, ``("close",)`` ends
    it, ``None`` ends the worker (once its passes are done). To the parent:
    ``("rows", key, rows)`` as each task ends, ``("failed", message)`` before
    an exit for any other failure. ``hook`` is :data:`_worker_hook`'s value in the parent.
    """
    from .local import _exit_with_parent

    _exit_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    cond = threading.Condition()
    passes: deque[tuple[int, _Feed]] = deque()
    keys: dict[int, int] = {}  # id(task) -> the parent's key
    stopped = threading.Event()

    def receive() -> None:
        current = None
        try:
            while (message := tasks_conn.recv()) is not None:
                with cond:
                    if message[0] == "pass":
                        current = _Feed((), closed=False, cond=cond)
                        passes.append((message[1], current))
                    elif message[0] == "task":
                        keys[id(message[2])] = message[1]
                        current.tasks.append(message[2])
                    elif message[0] == "close":
                        current.closed = True
                    cond.notify_all()
        except (EOFError, OSError):
            pass  # the parent is gone (the parent watch ends this process)
        finally:
            with cond:
                if current is not None:
                    current.closed = True
                stopped.set()
                cond.notify_all()

    sent = 0
    warm: set[int] = set()
    try:
        # FMUs loaded, lane loops compiled before the first task's clock starts
        lane_preflight(warm_lanes)
        warm.add(warm_lanes)
        rows_conn.send(("ready",))
        threading.Thread(target=receive, name="rths-lanes-receive", daemon=True).start()
        while True:
            with cond:
                while not passes and not stopped.is_set():
                    cond.wait()
                if not passes:
                    break
                n, feed = passes.popleft()
            if hook is not None:
                hook(wid, sent)
            if n not in warm:
                lane_preflight(n)
                warm.add(n)
            for task, rows in _pass(feed, n):
                with cond:
                    key = keys.pop(id(task))
                rows_conn.send(("rows", key, rows))
                sent += 1
                if hook is not None:
                    hook(wid, sent)
    except Exception as exc:
        with contextlib.suppress(Exception):
            rows_conn.send(("failed", str(exc) if isinstance(exc, RthsInputError) else repr(exc)))
        os._exit(1)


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
        require_count("--lanes", option, MAX_LANES, LANES_WHY)
        if option > 1 and engine != "fmu":
            raise RthsInputError(
                f"--lanes {option}: lanes run the FMU engine; use --engine fmu (or --lanes 1)"
            )
        return option
    if engine != "fmu":
        return 1
    return DEFAULT_FMU_LANES if study_lanes is None else study_lanes
