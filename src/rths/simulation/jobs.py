"""Runs as jobs: what every engine's pool (:meth:`Engine.run_jobs`) takes.

A *job* is one run (a :class:`~rths.simulation.system.System` with its
reference and divergence limit) and what to call when it ends. Callers that
make many runs (:func:`rths.simulation.run.simulate_many`, the critical-delay
searches of :func:`rths.simulation.criticaldelay.find_critical_delays_many`,
a study's tasks in :mod:`rths.batch.lanepool`) hand their runs to an engine as
jobs through ``next_job()``: the native engine (and any engine without lanes)
runs them one after another (:func:`run_one_by_one`), the FMU engine through
a lane pool of rths's lane FMUs, where a lane whose run ended takes the next
job at once (:mod:`rths.fmi.lanemaster`). :class:`JobQueue` is the queue they
share: the most work left first.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, NamedTuple

if TYPE_CHECKING:
    import numpy as np

    from .system import System


class Job(NamedTuple):
    """One run for an engine's pool.

    Attributes
    ----------
    system : System
        With its ground motion.
    x_exact : numpy.ndarray or None
        The reference displacement [m] (None: no error summaries).
    limit : float
        |x| [m] beyond which the run is unstable and stopped.
    done : callable
        ``done(summary)`` when the run ends (the summary holds at least the
        fields of :data:`rths.simulation.native.SUMMARY_FIELDS`), or
        ``done(summary, history)`` when ``record``: ``history[0]`` the
        displacement x_0 ... x_{n-1} [m], ``history[1]`` the measured
        displacement [m] (the first two rows of
        :data:`rths.simulation.native.HISTORY_ROWS`). It may queue more jobs.
    record : bool
        Hand the x and x_m histories to ``done``.
    """

    system: System
    x_exact: np.ndarray | None
    limit: float
    done: Callable
    record: bool = False


class JobQueue:
    """Items (jobs, or what carries them) by priority: the largest first, FIFO among equals.

    A pool's callers give each job the steps of work it stands for (its
    record's length, or what its case still has to run), so that the runs on
    a batch's critical path start first.
    """

    def __init__(self) -> None:
        self._heap: list = []
        self._order = itertools.count()

    def push(self, item: Any, priority: float) -> None:
        """Queue ``item`` with ``priority`` (larger: sooner)."""
        heapq.heappush(self._heap, (-priority, next(self._order), item))

    def pop(self) -> Any:
        """The next item, or None when the queue is empty."""
        return heapq.heappop(self._heap)[2] if self._heap else None

    def retain(self, keep: Callable[[Any], bool]) -> None:
        """Drop the items for which ``keep(item)`` is false (the order stays)."""
        self._heap = [entry for entry in self._heap if keep(entry[2])]
        heapq.heapify(self._heap)

    def clear(self) -> None:
        self._heap.clear()

    def __iter__(self) -> Iterator:
        """The items queued (in no particular order)."""
        return (entry[2] for entry in self._heap)

    def __len__(self) -> int:
        return len(self._heap)


def run_one_by_one(engine, next_job: Callable[[], Job | None], outbox: list) -> Iterator:
    """A pool of one run at a time: ``engine.run`` of every job ``next_job()`` gives.

    A generator: after each job's ``done``, it yields what ``done`` put in
    ``outbox`` (the protocol of :meth:`rths.fmi.lanemaster.LaneCosim.iter_jobs`).
    """
    while (job := next_job()) is not None:
        raw = engine.run(job.system, x_exact=job.x_exact, record=job.record, limit=job.limit)
        if job.record:
            job.done(raw.summary, raw.history[:2])
        else:
            job.done(raw.summary)
        while outbox:
            yield outbox.pop(0)


def drain(jobs: Iterator) -> None:
    """Run a pool generator (:meth:`Engine.iter_jobs`) to its end."""
    for _ in jobs:
        pass


__all__ = ["Job", "JobQueue", "drain", "run_one_by_one"]
