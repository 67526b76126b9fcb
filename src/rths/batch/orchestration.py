"""Running a study: tasks on workers, committed one by one, resumable.

Output directory
----------------
``rths study FILE --out DIR`` (:func:`run_study`) writes::

    DIR/study.toml          copy of the study file (as read)
    DIR/manifest.json       study hash, task counts, engine, times, runs
    DIR/tasks/<id>.parquet  one file per finished task (its rows), the commit log
    DIR/results.parquet     every finished task of the study, in task order

Loss-free and resumable
-----------------------
Each finished task is committed on its own: its rows are written to
``tasks/<id>.parquet.tmp-<pid>``, flushed to disk and renamed onto
``tasks/<id>.parquet`` (``os.replace``, atomic on POSIX and Windows). A task
file therefore either is complete or does not exist, whatever kills the
process and whenever. ``results.parquet`` and ``manifest.json`` are replaced
the same way, so they too are never half-written; they are rebuilt from the
task files at the end of every run, also after an error or Ctrl-C (SIGINT or
SIGTERM). After a SIGKILL they may be stale until the next run.

Running the same study into the same ``DIR`` again skips every task whose file
holds ``status == "ok"`` rows; tasks recorded with ``status == "error"`` are
run again (errors may be transient, or fixed in between; a deterministic one
is simply recorded again). A task is identified by the hash of its inputs
(:mod:`rths.batch.study`), so an edited study reuses the finished tasks it still
has. The directory is locked while a study runs in it.

Execution
---------
* ``workers == 1``: tasks run in this process, one after the other.
* ``workers > 1``: a :class:`concurrent.futures.ProcessPoolExecutor` with the
  ``spawn`` start method (no state inherited from the parent; workers ignore
  SIGINT so that Ctrl-C is handled once, by the parent). A worker that dies
  (e.g. a crash inside an FMU) breaks the pool: the pool is rebuilt and the
  tasks that were running are retried one at a time, so that the task that
  kills its worker is identified and recorded as an error. A worker whose
  parent dies (``kill -9``) exits within :data:`PARENT_POLL_S` (and with the
  workers the multiprocessing resource tracker), so nothing is left orphaned
  (:mod:`rths.batch.local`).
* ``scheduler``: a Dask distributed cluster (``distributed.Client(address)``);
  the workers need rths installed. On the ``fmu`` engine with lanes L > 1 the
  lane tasks go in batches, each run through its worker process's lane pool
  (:func:`~rths.batch.cluster.dask_batches`); the other tasks one by one. Results come back to this process, which
  writes them, so the workers need no shared file system. The address is
  checked (``tcp://HOST:PORT``) before anything runs, and connecting, the
  handshake included, has a deadline (:data:`DASK_CONNECT_TIMEOUT_S`;
  :mod:`rths.batch.cluster`).
* ``engine = "fmu"`` with lanes L > 1 (no ``scheduler``): the tasks' runs go
  through lane pools (:mod:`rths.batch.lanepool`): one in this process with
  ``workers == 1`` or tasks that fit in one pool, else one in each of up to
  ``workers`` spawn processes (:func:`~rths.batch.lanepool.lane_plan`), fed tasks
  longest record first as they finish theirs (at most L + 2 each in flight).
  A lane worker that dies gives its tasks in flight error rows; the others
  run on the processes left (an error if none is left).

With the ``fmu`` engine, this process first builds and loads the FMUs and makes
a tiny run (:func:`rths.batch.tasks.preflight`): an FMU set that cannot be built or loaded is
one clear error before any task starts, not an error row per task.

Each worker process caches the motions it has loaded and one engine per thread
(:mod:`rths.batch.tasks`, the module a worker imports). Tasks return summaries only (a few hundred bytes per
target), never histories. Results do not depend on the number of workers or
the backend: every task is computed independently and the rows are sorted by
task order.

This module keeps :func:`run_study` and re-exports the names callers use; the
parts are :mod:`~rths.batch.schema` (the results columns),
:mod:`~rths.batch.tasks` (one task), :mod:`~rths.batch.local` and
:mod:`~rths.batch.cluster` (the backends) and :mod:`~rths.batch.store` (the
study directory).
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from .. import __version__
from ..errors import MAX_WORKERS, WORKERS_WHY, RthsInputError, require_count

# The study's parts, and the names callers import from here (rths.cli.study, tests):
# the schema, one task, the backends (local processes, Dask) and the store.
from .cluster import (
    DASK_CONNECT_TIMEOUT_S,
    _close_client,
    _dask,
    _dask_client,
    _slots,
    check_scheduler_address,
    dask_batches,
    dask_preflight,
)
from .lanepool import lane_capable, lane_plan, lane_preflight, resolve_lanes, run_tasks_lanes
from .local import _pool, _serial
from .schema import results_schema
from .store import (
    MANIFEST_FILE,
    MANIFEST_FORMAT,
    MANIFEST_FORMAT_VERSION,
    RESULTS_FILE,
    STUDY_COPY,
    _atomic_write,
    _created,
    _locked,
    _now,
    _require_writable,
    _TaskStore,
    _unwritable,
    _write_json,
    consolidate,
    read_manifest,
    task_status,
)
from .study import Study, Task
from .tasks import preflight, run_task

__all__ = [
    "MANIFEST_FORMAT",
    "StudyReport",
    "check_scheduler_address",
    "consolidate",
    "preflight",
    "read_manifest",
    "results_schema",
    "run_study",
    "run_task",
    "task_status",
]


# --------------------------------------------------------------------------
# A study run
# --------------------------------------------------------------------------
@dataclass
class StudyReport:
    """What a call of :func:`run_study` did.

    Attributes
    ----------
    out : Path
        The study directory.
    task_count : int
        Tasks of the study.
    skipped : int
        Tasks already finished (ok) before this run.
    ran : int
        Tasks run (and committed) by this run.
    ok, errors : int
        Finished tasks of the study (all runs) with status ok / error.
    pending : int
        Tasks not finished (``--limit``, or an interruption).
    status : str
        ``complete`` (no task pending), ``incomplete`` (``--limit``) or ``interrupted``.
    elapsed_s : float
        Wall time of this run [s].
    """

    out: Path
    task_count: int
    skipped: int = 0
    ran: int = 0
    ok: int = 0
    errors: int = 0
    pending: int = 0
    status: str = "running"
    elapsed_s: float = 0.0
    error_samples: list[str] = field(default_factory=list)


def _check_workers(workers: int | None) -> int:
    if workers is None:
        return os.cpu_count() or 1
    return require_count("--workers", workers, MAX_WORKERS, WORKERS_WHY)


def run_study(
    study: Study,
    out: str | Path,
    *,
    engine: str | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    limit: int | None = None,
    progress: bool = True,
    connect_timeout_s: float | None = None,
    lanes: int | None = None,
) -> StudyReport:
    """Run (or resume) a study into the directory ``out``.

    Parameters
    ----------
    study : rths.batch.study.Study
        The validated study (:func:`rths.batch.study.load_study`).
    out : str or Path
        Study directory (created if needed); see the module docstring.
    engine : {"native", "fmu"}, optional
        Overrides the study's engine. A directory holds the results of one
        engine: resuming with another is an error.
    workers : int, optional
        Local worker processes (default ``os.cpu_count()``; 1 runs in this
        process). Ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:port``).
    limit : int, optional
        Run at most this many of the pending tasks (first in task order).
    progress : bool
        Show a progress bar on stderr (only when stderr is a terminal).
    connect_timeout_s : float, optional
        How long to wait for the ``scheduler`` to answer [s] (default
        :data:`DASK_CONNECT_TIMEOUT_S`).
    lanes : int, optional
        Systems per lane FMU call on the ``fmu`` engine (overrides the study's
        ``lanes``; :func:`rths.batch.lanepool.resolve_lanes`). With L > 1 and no
        ``scheduler``, the tasks run through lane pools (:mod:`rths.batch.lanepool`):
        one in this process with ``workers == 1`` or tasks that fit in one pool,
        else one in each of up to ``workers`` processes
        (:func:`rths.batch.lanepool.lane_plan`);
        1 runs them one by one on the single-system FMUs. With ``scheduler``,
        the lane tasks go to the Dask workers in batches, each run through its
        worker's lane pool (:func:`rths.batch.cluster.dask_batches`).

    Returns
    -------
    StudyReport

    Raises
    ------
    RthsInputError
        Bad options, a directory locked by another run or holding another
        engine's results, an engine that cannot run (:func:`preflight`), a
        malformed or unreachable scheduler, a directory that cannot be
        written (the task files already there are left as they are).
    KeyboardInterrupt
        On Ctrl-C (or SIGTERM in the CLI), after the finished tasks are
        consolidated and the manifest says ``interrupted``.
    """
    t_start = time.perf_counter()
    started = _now()
    tasks = study.tasks(engine)
    engine = tasks[0].engine if tasks else (engine or study.engine)
    n_lanes = resolve_lanes(study.lanes, lanes, engine)
    workers, scheduler, connect_timeout_s = _check_run_options(
        workers, scheduler, connect_timeout_s, limit
    )
    root = Path(out)
    _require_writable(root)
    schema = results_schema(study.probe_delays)
    store = _TaskStore(root, schema)
    report = StudyReport(root, len(tasks))

    with _created(root), _locked(root), contextlib.ExitStack() as cleanup:
        previous = read_manifest(root) or {}
        if previous.get("engine") not in (None, engine) and any(store.dir.glob("*.parquet")):
            raise RthsInputError(
                f"{root} holds results computed with the {previous['engine']} engine; "
                f"resume with --engine {previous['engine']} or use another --out"
            )
        store.clean_temporaries()
        status = store.status(t.task_id for t in tasks)
        todo = [t for t in tasks if status.get(t.task_id) != "ok"]
        report.skipped = len(tasks) - len(todo)
        if limit is not None:
            todo = todo[:limit]
        client = batches = None
        if todo:  # before the study copy, the manifest or any task file is written
            client, batches = _get_ready(
                todo, engine, n_lanes, workers, scheduler, connect_timeout_s
            )
            if client is not None:
                cleanup.callback(_close_client, client)  # also if nothing ever runs
        _write_study_copy(root, store, study)
        # the directory's history of runs (bounded: a manifest stays small)
        runs = list(previous.get("runs", []))[-99:]
        run_record = {
            "study_hash": study.digest,
            "started_utc": started,
            "ended_utc": None,
            "engine": engine,
            "workers": None if scheduler else workers,
            "lanes": n_lanes,
            "scheduler": scheduler,
            "limit": limit,
            "tasks_run": 0,
            "status": "running",
        }
        manifest = functools.partial(
            _manifest, study, len(tasks), engine, started, runs + [run_record]
        )
        n_ok0 = sum(1 for s in status.values() if s == "ok")
        try:
            _write_json(root / MANIFEST_FILE, manifest("running", n_ok0, len(status) - n_ok0))
        except OSError as exc:
            raise _unwritable(root, exc, exc.filename or root) from None

        state = "interrupted"
        bar = _progress_bar(len(tasks), report.skipped, progress)
        if client is not None:
            results = _dask(batches, client)
        elif n_lanes > 1:
            results = run_tasks_lanes(todo, n_lanes, workers)
        elif workers == 1 or len(todo) <= 1:
            results = _serial(todo, engine)
        else:
            results = _pool(todo, engine, min(workers, len(todo)))
        failure: BaseException | None = None
        try:
            _commit_results(results, store, report, run_record, bar)
            state = "complete"
        except BaseException as exc:
            failure = exc
            raise
        finally:
            with contextlib.suppress(Exception):
                results.close()
            if bar is not None:
                bar.close()
            try:
                report.ok, report.errors = consolidate(root, tasks, schema)
                report.pending = len(tasks) - report.ok - report.errors
                if state == "complete" and report.pending:
                    state = "incomplete"
                report.status = state
                run_record["status"] = state
                run_record["ended_utc"] = _now()
                _write_json(root / MANIFEST_FILE, manifest(state, report.ok, report.errors))
            except OSError as exc:
                # The task files are the results; only their summary could not be
                # written. Report the first failure (if any), else this one.
                if failure is None:
                    raise _unwritable(root, exc, exc.filename or root) from None
            report.elapsed_s = time.perf_counter() - t_start
    return report


def _check_run_options(
    workers: int | None, scheduler: str | None, connect_timeout_s: float | None, limit: int | None
) -> tuple[int | None, str | None, float]:
    """:func:`run_study`'s options checked: (workers, scheduler, connect timeout [s])."""
    if scheduler is None:
        workers = _check_workers(workers)
    else:
        scheduler = check_scheduler_address(scheduler)
    if connect_timeout_s is None:
        connect_timeout_s = DASK_CONNECT_TIMEOUT_S
    elif not (isinstance(connect_timeout_s, (int, float)) and connect_timeout_s > 0):
        raise RthsInputError(f"--scheduler-timeout must be > 0 s, got {connect_timeout_s!r}")
    if limit is not None and (isinstance(limit, bool) or not isinstance(limit, int) or limit < 0):
        raise RthsInputError(f"--limit must be an integer >= 0, got {limit!r}")
    return workers, scheduler, connect_timeout_s


def _get_ready(
    todo: list[Task],
    engine: str,
    n_lanes: int,
    workers: int | None,
    scheduler: str | None,
    connect_timeout_s: float,
) -> tuple[Any, Any]:
    """Check that the engine runs (build the lane FMUs); the Dask client and batches, if any.

    The scheduler is reached first: an unreachable one is one line at once,
    before the FMUs are built.
    """
    if scheduler is None:
        preflight(engine)
        n_capable = sum(1 for t in todo if lane_capable(t))
        if n_lanes > 1 and n_capable:
            # the pool size of each process, so that worker processes find their
            # FMUs built (and make the tiny run themselves, at the same time)
            procs, pool_lanes = lane_plan(n_lanes, n_capable, workers)
            lane_preflight(pool_lanes, run=procs == 1)
        return None, None
    client = _dask_client(scheduler, connect_timeout_s)
    try:
        preflight(engine)
        batches = dask_batches(todo, n_lanes, _slots(client))
        dask_preflight(batches)
    except BaseException:
        _close_client(client)
        raise
    return client, batches


def _write_study_copy(root: Path, store: _TaskStore, study: Study) -> None:
    """The run's first writes: the task directory and the study copy."""
    try:  # a full disk is one error naming --out
        store.dir.mkdir(exist_ok=True)
        _atomic_write(root / STUDY_COPY, lambda tmp: tmp.write_text(study.text, encoding="utf-8"))
    except OSError as exc:
        raise _unwritable(root, exc, exc.filename or root) from None


def _manifest(
    study: Study,
    task_count: int,
    engine: str,
    started: str,
    runs: list[dict[str, Any]],
    state: str,
    ok: int,
    errors: int,
) -> dict[str, Any]:
    """The manifest of a study directory in ``state`` with ``ok`` and ``errors`` tasks."""
    return {
        "format": MANIFEST_FORMAT,
        "format_version": MANIFEST_FORMAT_VERSION,
        "study": study.name,
        "study_file": str(study.path.resolve()),
        "study_copy": STUDY_COPY,
        "study_hash": study.digest,
        "task_count": task_count,
        "done": ok + errors,
        "ok": ok,
        "errors": errors,
        "pending": task_count - ok - errors,
        "status": state,
        "engine": engine,
        "rths_version": __version__,
        "started_utc": started,
        "ended_utc": None if state == "running" else _now(),
        "results": RESULTS_FILE,
        "runs": runs,
    }


def _commit_results(
    results: Any, store: _TaskStore, report: StudyReport, run_record: dict[str, Any], bar: Any
) -> None:
    """Store every finished task's rows as it arrives; count the runs and errors."""
    n_err = 0
    for task, rows in results:
        try:
            store.commit(task, rows)
        except OSError as exc:
            raise _unwritable(store.root, exc, store.path(task.task_id)) from None
        report.ran += 1
        run_record["tasks_run"] = report.ran
        if rows and rows[0]["status"] != "ok":
            n_err += 1
            if len(report.error_samples) < 5:
                report.error_samples.append(f"{task.motion.record_id}: {rows[0]['error']}")
        if bar is not None:
            bar.update(1)
            if n_err:
                bar.set_postfix(errors=n_err, refresh=False)


def _progress_bar(total: int, initial: int, enabled: bool):
    if not enabled or not sys.stderr.isatty():
        return None
    return tqdm(total=total, initial=initial, unit="task", file=sys.stderr, dynamic_ncols=True)
