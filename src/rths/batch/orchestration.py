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
  workers the multiprocessing resource tracker), so nothing is left orphaned.
* ``scheduler``: a Dask distributed cluster (``distributed.Client(address)``);
  the workers need rths installed. Results come back to this process, which
  writes them, so the workers need no shared file system. The address is
  checked (``tcp://HOST:PORT``) before anything runs, and connecting, the
  handshake included, has a deadline (:data:`DASK_CONNECT_TIMEOUT_S`).

With the ``fmu`` engine, this process first builds and loads the FMUs and makes
a tiny run (:func:`preflight`): an FMU set that cannot be built or loaded is
one clear error before any task starts, not an error row per task.

Each worker process caches the motions it has loaded (:func:`_load_motion`) and
one engine per thread. Tasks return summaries only (a few hundred bytes per
target), never histories. Results do not depend on the number of workers or
the backend: every task is computed independently and the rows are sorted by
task order.
"""

from __future__ import annotations

import contextlib
import functools
import json
import multiprocessing
import os
import signal
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from .. import __version__
from ..errors import RthsInputError, check_writable, output_error
from ..motions import G, Motion, load_motion
from .study import Study, Task, probe_column, probe_ductility_column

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

#: Name of the manifest format (key ``format`` of ``manifest.json``).
MANIFEST_FORMAT = "rths-study-manifest"
MANIFEST_FORMAT_VERSION = 1

RESULTS_FILE = "results.parquet"
MANIFEST_FILE = "manifest.json"
STUDY_COPY = "study.toml"
TASKS_DIR = "tasks"
_LOCK_FILE = ".lock"

#: Motions kept per worker process (a resampled far-field record is ~0.5 MB).
MOTION_CACHE_SIZE = 128

#: How long to try to reach a Dask scheduler before giving up [s] (default of
#: ``run_study(connect_timeout_s=...)``, ``rths study --scheduler-timeout``).
DASK_CONNECT_TIMEOUT_S = 5.0

#: How often a pool worker checks that the process that started it is alive [s].
PARENT_POLL_S = 0.5

# Tasks submitted ahead per worker: enough to keep workers busy while the
# parent writes results, few enough that Ctrl-C cancels almost everything.
_QUEUE_PER_WORKER = 2

# --------------------------------------------------------------------------
# Results schema
# --------------------------------------------------------------------------
# (column, type, description). Units are in the names or the descriptions.
_COLUMNS_BEFORE_PROBES: list[tuple[str, pa.DataType, str]] = [
    ("task_id", pa.string(), "hash of the task's inputs"),
    ("task_index", pa.int64(), "position of the task in the study"),
    ("study", pa.string(), "study name"),
    ("record_id", pa.string(), "built-in ID (farfield/2/a) or file path"),
    ("record", pa.int64(), "record number (files: position among the study's files)"),
    ("component", pa.string(), "a/b for built-ins, null for files"),
    ("component_name", pa.string(), "component as the record names it (e.g. LOS000)"),
    ("rsn", pa.int64(), "PEER record sequence number"),
    ("event", pa.string(), "earthquake"),
    ("station", pa.string(), "recording station"),
    ("pga_g", pa.float64(), "PGA of the record as loaded, before scaling [g]"),
    ("motion_dt", pa.float64(), "sampling step of the record [s]"),
    ("duration", pa.float64(), "duration of the record [s]"),
    ("scale", pa.float64(), "study scale factor (null with scale_to_pga)"),
    ("scale_to_pga_g", pa.float64(), "target PGA [g] (null with scales)"),
    ("fema_normalized", pa.bool_(), "FEMA P695 normalisation applied"),
    ("applied_scale", pa.float64(), "total factor applied to the record [-]"),
    ("natural_frequency", pa.float64(), "f [Hz]"),
    ("damping_ratio", pa.float64(), "zeta [-]"),
    ("mass", pa.float64(), "m [kg]"),
    ("preset", pa.string(), "specimen preset"),
    ("params", pa.string(), "Bouc-Wen parameter overrides as JSON ({} when none)"),
    ("yield_displacement", pa.float64(), "u_y given by the study [m] (null with R)"),
    ("strength_ratio", pa.float64(), "R given by the study [-] (null with u_y)"),
    ("resolved_yield_displacement", pa.float64(), "u_y the runs used [m]"),
    ("energy_normalisation", pa.string(), "energy normalisation of degradation"),
    ("actuator", pa.string(), "actuator label (model[+compensation][@tau_c])"),
    ("actuator_model", pa.string(), "actuator model"),
    ("compensation", pa.string(), "delay compensation"),
    ("compensation_delay_s", pa.float64(), "tau_c assumed [s] (null: the delay)"),
    ("integrator", pa.string(), "integration algorithm"),
    ("dt", pa.float64(), "integration step [s]"),
    ("max_delay_s", pa.float64(), "search bound [s]"),
    ("target_pct", pa.float64(), "MAX-error target [%]"),
    ("critical_delay_s", pa.float64(), "critical delay [s] (censored: the bound)"),
    ("censored", pa.bool_(), "error never reached the target up to the bound"),
    ("ductility", pa.float64(), "ductility demand of the exact run [-]"),
    ("ductility_at_critical", pa.float64(), "ductility demand at the critical delay [-]"),
    ("max_error_at_critical_pct", pa.float64(), "MAX error at the critical delay [%]"),
    ("exact_peak_displacement", pa.float64(), "peak displacement of the exact run [m]"),
    ("n_runs", pa.int64(), "delayed runs of the search"),
]
_COLUMNS_AFTER_PROBES: list[tuple[str, pa.DataType, str]] = [
    ("status", pa.string(), "ok or error"),
    ("error", pa.string(), "error message (null when ok)"),
    ("engine", pa.string(), "native or fmu"),
    ("rths_version", pa.string(), "rths version that computed the row"),
    ("elapsed_s", pa.float64(), "wall time of the task [s]"),
]


def results_schema(probe_delays: Iterable[float] = ()) -> pa.Schema:
    """Arrow schema of ``results.parquet`` (and of every task file).

    Parameters
    ----------
    probe_delays : iterable of float
        The study's probe delays [s]; each adds a float column
        ``max_error_pct_at_<N>ms`` (:func:`rths.batch.study.probe_column`) after ``n_runs``.
    """
    probe_delays = list(probe_delays)
    probes = [
        (probe_column(d), pa.float64(), f"MAX error at a delay of {d * 1e3:g} ms [%]")
        for d in probe_delays
    ] + [
        (
            probe_ductility_column(d),
            pa.float64(),
            f"ductility demand of the run with a delay of {d * 1e3:g} ms [-]",
        )
        for d in probe_delays
    ]
    cols = _COLUMNS_BEFORE_PROBES + probes + _COLUMNS_AFTER_PROBES
    return pa.schema(
        [pa.field(name, kind, metadata={"description": desc}) for name, kind, desc in cols]
    )


# --------------------------------------------------------------------------
# One task (runs in a worker)
# --------------------------------------------------------------------------
@functools.lru_cache(maxsize=MOTION_CACHE_SIZE)
def _load_motion(spec: str) -> Motion:
    """A motion as loaded, cached per worker process (motions are read-only)."""
    return load_motion(spec)


_engines = threading.local()


def _engine(name: str):
    """This thread's engine ``name``: created once, reused by every task.

    Per thread because a Dask worker runs tasks in threads and an engine (the
    FMU one in particular) holds per-instance state.
    """
    from ..simulation.engines import get_engine

    cache = _engines.__dict__.setdefault("by_name", {})
    if name not in cache:
        cache[name] = get_engine(name)
    return cache[name]


def _task_row_base(task: Task) -> dict[str, Any]:
    """The columns of a task's rows that the inputs fix."""
    m, sc, st, sp, act = task.motion, task.scaling, task.structure, task.specimen, task.actuator
    return {
        "task_id": task.task_id,
        "task_index": task.index,
        "study": task.study,
        "record_id": m.record_id,
        "record": m.record,
        "component": m.component,
        "scale": sc.scale,
        "scale_to_pga_g": sc.scale_to_pga_g,
        "fema_normalized": sc.fema_normalize,
        "natural_frequency": st.natural_frequency,
        "damping_ratio": st.damping_ratio,
        "mass": st.mass,
        "preset": sp.preset,
        # JSON so that one string column holds any set of overrides
        "params": json.dumps(sp.overrides),
        "yield_displacement": sp.yield_displacement,
        "strength_ratio": sp.strength_ratio,
        "energy_normalisation": sp.energy_normalisation,
        "actuator": act.label,
        "actuator_model": act.model,
        "compensation": act.compensation,
        "compensation_delay_s": act.compensation_delay,
        "integrator": task.integrator,
        "dt": task.dt,
        "max_delay_s": task.search.max_delay,
        "engine": task.engine,
        "rths_version": __version__,
    }


def run_task(task: Task) -> list[dict[str, Any]]:
    """Run one task: exact run, critical-delay search for every target, probes.

    Never raises for a failure of the task itself (an unreadable motion, an
    exact run that diverges, an engine error): the rows then have
    ``status == "error"`` and the message in ``error``. Only interruptions
    (KeyboardInterrupt, SystemExit) propagate.

    Parameters
    ----------
    task : rths.batch.study.Task

    Returns
    -------
    list of dict
        One row per target of ``task.targets_pct`` (in that order), with the
        columns of :func:`results_schema`.
    """
    from ..simulation.criticaldelay import find_critical_delays  # heavy (scipy): in the worker

    t0 = time.perf_counter()
    base = _task_row_base(task)
    probes = _empty_probes(task)
    try:
        loaded, motion = task.load_motion(_load_motion)
        meta = loaded.metadata
        base.update(
            component_name=meta.get("component"),
            rsn=meta.get("rsn"),
            event=meta.get("event"),
            station=meta.get("station"),
            pga_g=meta.get("pga_g") if meta.get("pga_g") is not None else loaded.pga / G,
            motion_dt=loaded.dt,
            duration=loaded.duration,
            applied_scale=float(motion.metadata.get("scale", 1.0)) / float(meta.get("scale", 1.0)),
        )
        prepared = task.prepare(_engine(task.engine), motion)
        actuator = task.actuator.actuator()
        search = task.search
        results, _ = find_critical_delays(
            prepared, actuator, search.targets_pct, search.max_delay, **search.options()
        )
        for d in search.probe_delays:
            summary, _ = prepared.run(replace(actuator, delay=d))
            probes[probe_column(d)] = float(summary.max_error_pct)
            if summary.ductility is not None:
                probes[probe_ductility_column(d)] = float(summary.ductility)
        base["resolved_yield_displacement"] = prepared.yield_displacement
        base["exact_peak_displacement"] = float(prepared.exact.summary["peak_displacement"])
        del prepared, motion  # nothing of the runs outlives the task but the summaries
        elapsed = time.perf_counter() - t0
        return [
            {
                **base,
                "target_pct": r.target_pct,
                "critical_delay_s": r.critical_delay_s,
                "censored": bool(r.censored),
                "ductility": r.ductility,
                "ductility_at_critical": r.ductility_at_critical,
                "max_error_at_critical_pct": r.max_error_at_critical_pct,
                "n_runs": r.n_runs,
                **probes,
                "status": "ok",
                "error": None,
                "elapsed_s": elapsed,
            }
            for r in results
        ]
    except Exception as exc:  # a task's failure is data, not a reason to stop the study
        return error_rows(task, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0, base)


def _empty_probes(task: Task) -> dict[str, None]:
    """The probe columns of a task's rows, not yet measured."""
    cols = [probe_column(d) for d in task.probe_delays]
    cols += [probe_ductility_column(d) for d in task.probe_delays]
    return dict.fromkeys(cols)


def error_rows(
    task: Task, message: str, elapsed_s: float = 0.0, base: dict[str, Any] | None = None
) -> list[dict[str, Any]]:
    """Rows (one per target) recording that ``task`` failed with ``message``."""
    base = _task_row_base(task) if base is None else base
    return [
        {
            **base,
            "target_pct": float(t),
            **_empty_probes(task),
            "status": "error",
            "error": message,
            "elapsed_s": elapsed_s,
        }
        for t in task.targets_pct
    ]


def _init_worker(engine: str, parent_pid: int | None = None) -> None:
    """Initialise a pool worker: watch the parent, ignore Ctrl-C (the parent handles it), warm up."""
    if parent_pid is not None:
        _exit_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _warm_up(engine)


def _exit_with_parent(parent_pid: int, poll_s: float = PARENT_POLL_S) -> None:
    """End this process as soon as the process ``parent_pid`` that started it is gone.

    A pool worker blocks on its task queue, and it holds both ends of that
    queue's pipe itself, so it never sees an end-of-file when its parent is
    killed (``kill -9``, the OOM killer): without this it would live on,
    adopted by init, together with the multiprocessing resource tracker whose
    pipe it keeps open. A daemon thread polls ``os.getppid()`` (which changes
    when the parent dies, on every POSIX system) and calls ``os._exit`` (no
    clean-up: nothing of a worker is worth keeping once its parent is gone).
    """
    if os.getppid() != parent_pid:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="rths-parent-watch", daemon=True).start()


def _tiny_run(engine: str) -> None:
    """One exact and one delayed run of 64 steps on ``engine`` (this thread's instance)."""
    import numpy as np

    from ..physics.actuators import Actuator
    from ..simulation.run import Specimen, Structure, prepare

    ag = np.sin(np.linspace(0.0, 6.0, 64))
    prepared = prepare(
        ag,
        0.01,
        Structure(1.0),
        Specimen("none", yield_displacement=1e-3),
        "CR",
        _engine(engine),
    )
    prepared.run(Actuator(0.015))


def _warm_up(engine: str) -> None:
    """Import, create the engine and make one tiny run (JIT/cache load, FMU set-up).

    So that the first task's ``elapsed_s`` measures the task, not the start-up.
    """
    from ..simulation import criticaldelay  # noqa: F401

    try:
        _tiny_run(engine)
    except Exception:  # a broken engine is reported by the first task that uses it
        pass


def preflight(engine: str) -> None:
    """Check, in this process, that ``engine`` can run before any task is started.

    For the ``fmu`` engine: build (or find in the cache) the FMUs with
    :func:`rths.fmi.build.ensure_fmus`, then load and instantiate them and make a
    tiny run through :mod:`rths.fmi.engine`. Without this check an FMU set that
    cannot be built or loaded would make every task fail, one by one, and
    fill the study directory with error rows. Building here, once, also
    spares the pool workers from racing to build the same set.
    The native engine needs no check.

    Raises
    ------
    RthsInputError
        The FMUs cannot be built, loaded or run; the message says which.
    """
    if engine != "fmu":
        return
    from ..fmi.build import cache_root, ensure_fmus  # standard library and numpy only

    try:
        fmus = ensure_fmus()
    except Exception as exc:
        # an RthsInputError names its cause already (an unwritable RTHS_FMU_CACHE)
        why = str(exc) if isinstance(exc, RthsInputError) else f"{type(exc).__name__}: {exc}"
        raise RthsInputError(
            f"the fmu engine cannot run: building the FMUs failed "
            f"({why}); check RTHS_FMU_CACHE (now {cache_root()}) "
            "and the pythonfmu installation, or use --engine native"
        ) from None
    try:
        _tiny_run(engine)
    except Exception as exc:
        where = Path(next(iter(fmus.values()))).parent
        raise RthsInputError(
            f"the fmu engine cannot run: the FMUs in {where} do not load or run "
            f"({type(exc).__name__}: {exc}); use --engine native"
        ) from None


# --------------------------------------------------------------------------
# Backends: iterate (task, rows) as tasks finish
# --------------------------------------------------------------------------
def _serial(tasks: list[Task], engine: str) -> Iterator[tuple[Task, list[dict]]]:
    if tasks:
        _warm_up(engine)
    for task in tasks:
        yield task, run_task(task)


def _terminate_pool(executor: ProcessPoolExecutor) -> None:
    """Stop a pool now: cancel queued tasks and kill the workers.

    ``shutdown(wait=False)`` alone would leave running tasks to finish, and
    the interpreter waits for them at exit; an interrupted study must stop.
    """
    processes = list(getattr(executor, "_processes", {}).values())
    executor.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        with contextlib.suppress(Exception):
            p.kill()
    for p in processes:
        with contextlib.suppress(Exception):
            p.join(timeout=5)


def _pool(
    tasks: list[Task],
    engine: str,
    workers: int,
    func: Callable[[Task], list[dict]] = run_task,
) -> Iterator[tuple[Task, list[dict]]]:
    """Run ``func`` on each task in a spawn process pool; yield (task, rows) as they finish.

    ``func`` must be importable by the workers (the default, :func:`run_task`).
    """
    ctx = multiprocessing.get_context("spawn")

    def new_pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(
            max_workers=workers,
            mp_context=ctx,
            initializer=_init_worker,
            initargs=(engine, os.getpid()),
        )

    todo = deque(tasks)
    suspects: deque[Task] = deque()  # were running when a worker died
    executor = new_pool()
    inflight: dict = {}
    try:
        while todo or suspects or inflight:
            # Suspects run alone, so that the one that kills its worker is known.
            if suspects:
                if not inflight:
                    t = suspects.popleft()
                    inflight[executor.submit(func, t)] = t
            else:
                while todo and len(inflight) < _QUEUE_PER_WORKER * workers:
                    t = todo.popleft()
                    inflight[executor.submit(func, t)] = t
            done, _ = wait(inflight, return_when=FIRST_COMPLETED)
            broken: list[Task] = []
            for fut in done:
                t = inflight.pop(fut)
                try:
                    rows = fut.result()
                except BrokenProcessPool:
                    broken.append(t)
                    continue
                yield t, rows
            if broken:
                # every task still in flight died with the pool as well
                broken += list(inflight.values())
                inflight.clear()
                _terminate_pool(executor)
                executor = new_pool()
                if len(broken) == 1:  # it ran alone and killed its worker: the culprit
                    yield broken[0], error_rows(broken[0], "the worker process died (crash?)")
                else:
                    suspects.extend(sorted(broken, key=lambda x: x.index))
    except BaseException:
        _terminate_pool(executor)
        raise
    executor.shutdown(wait=True)


def check_scheduler_address(address: str) -> str:
    """Return ``address`` if it is a Dask scheduler address ``tcp://HOST:PORT``, else raise.

    Checked before anything runs, so that a mistyped address is one line at
    once rather than an error from deep inside distributed after its retries.

    Raises
    ------
    RthsInputError
        The scheme is not ``tcp``, or the host or the port (1-65535) is missing.
    """
    from urllib.parse import urlsplit

    text = str(address).strip()
    form = "expected tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786"
    try:
        parts = urlsplit(text)
        port = parts.port
    except ValueError:
        raise RthsInputError(f"--scheduler {address!r} is not a valid address: {form}") from None
    if parts.scheme != "tcp":
        raise RthsInputError(
            f"--scheduler {address!r}: the scheme must be tcp:// "
            f"(got {parts.scheme + '://' if parts.scheme else 'none'}); {form}"
        )
    if not parts.hostname or port is None or not 0 < port < 65536:
        raise RthsInputError(f"--scheduler {address!r} needs a host and a port: {form}")
    if parts.path not in ("", "/") or parts.query or parts.fragment:
        raise RthsInputError(f"--scheduler {address!r}: {form}")
    return text


def _probe_scheduler(address: str, timeout_s: float) -> None:
    """Connect to the scheduler and complete distributed's handshake within ``timeout_s``.

    ``distributed.Client(timeout=...)`` bounds the TCP connection only: a peer
    that accepts it and never answers the handshake (a wrong service on that
    port, a hung scheduler) makes it wait for ever. Here the whole exchange
    has a deadline. It runs in its own thread and event loop, so that it works
    whether or not the caller has an event loop running.
    """
    import asyncio

    from distributed.comm import connect

    async def probe() -> None:
        comm = await asyncio.wait_for(connect(address, timeout=timeout_s), timeout_s)
        await comm.close()

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="rths-probe") as ex:
        ex.submit(asyncio.run, probe()).result()


def _dask_client(address: str, timeout_s: float):
    """A distributed Client of the scheduler at ``address``, or a one-line error."""
    import asyncio

    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - distributed is a dependency
        raise RthsInputError("--scheduler needs the 'distributed' package") from None
    try:
        _probe_scheduler(address, timeout_s)
        return Client(address, timeout=timeout_s, set_as_default=False)
    except (OSError, TimeoutError, asyncio.TimeoutError) as exc:
        why = str(exc) or "no answer"
        raise RthsInputError(
            f"cannot connect to the Dask scheduler {address} within {timeout_s:g} s "
            f"(--scheduler-timeout): is it running, and is that its address? ({why})"
        ) from None


def _close_client(client) -> None:
    with contextlib.suppress(Exception):
        client.close(timeout=10)


def _dask(tasks: list[Task], client) -> Iterator[tuple[Task, list[dict]]]:
    from distributed import as_completed

    inflight: dict[str, tuple[Any, Task]] = {}
    try:
        window = _QUEUE_PER_WORKER * max(1, sum(client.nthreads().values()))
        todo = deque(tasks)
        completed = as_completed(loop=client.loop)

        def submit() -> None:
            t = todo.popleft()
            # pure=False and a fresh key: a re-run recomputes, never reuses a cached result
            fut = client.submit(
                run_task, t, pure=False, key=f"rths-task-{t.task_id}-{uuid.uuid4().hex[:12]}"
            )
            inflight[fut.key] = (fut, t)
            completed.add(fut)

        while todo and len(inflight) < window:
            submit()
        for fut in completed:
            _, t = inflight.pop(fut.key)
            try:
                rows = fut.result()
            except Exception as exc:  # KilledWorker, or the task could not run remotely
                rows = error_rows(t, f"{type(exc).__name__}: {exc}")
            fut.release()
            if todo:
                submit()
            yield t, rows
    finally:
        with contextlib.suppress(Exception):
            if inflight:  # interrupted: do not leave work running on the cluster
                client.cancel([f for f, _ in inflight.values()], force=True)
        _close_client(client)


# --------------------------------------------------------------------------
# Storage
# --------------------------------------------------------------------------
def _atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Write ``path`` via a temporary file in the same directory and ``os.replace``.

    The data are flushed to disk before the rename, so the file named ``path``
    is always either the old complete one or the new complete one.
    """
    tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def _write_json(path: Path, doc: dict[str, Any]) -> None:
    def write(tmp: Path) -> None:
        tmp.write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n", encoding="utf-8")

    _atomic_write(path, write)


def _rows_table(rows: list[dict[str, Any]], schema: pa.Schema) -> pa.Table:
    return pa.Table.from_pylist(
        [{name: row.get(name) for name in schema.names} for row in rows], schema=schema
    )


@dataclass
class _TaskStore:
    """The task files of a study directory."""

    root: Path
    schema: pa.Schema

    @property
    def dir(self) -> Path:
        return self.root / TASKS_DIR

    def path(self, task_id: str) -> Path:
        return self.dir / f"{task_id}.parquet"

    def commit(self, task: Task, rows: list[dict[str, Any]]) -> None:
        table = _rows_table(rows, self.schema)
        _atomic_write(self.path(task.task_id), lambda tmp: pq.write_table(table, tmp))

    def clean_temporaries(self) -> int:
        """Delete temporary files left by a killed run (the directory is locked)."""
        n = 0
        for p in self.dir.glob("*.tmp-*"):
            with contextlib.suppress(OSError):
                p.unlink()
                n += 1
        return n

    def status(self, task_ids: Iterable[str]) -> dict[str, str]:
        """``{task_id: "ok" | "error"}`` of the tasks with a usable file.

        A file that cannot be read or has another schema (written by an
        older rths, say) counts as missing: the task is run again.
        """
        present = {p.stem for p in self.dir.glob("*.parquet")}
        out: dict[str, str] = {}
        for tid in task_ids:
            if tid not in present:
                continue
            try:
                f = pq.ParquetFile(self.path(tid))
                if not f.schema_arrow.equals(self.schema, check_metadata=False):
                    continue
                status = f.read(columns=["status"]).column("status").to_pylist()
            except Exception:  # unreadable: recompute
                continue
            if status:
                out[tid] = "ok" if all(s == "ok" for s in status) else "error"
        return out

    def read(self, task_id: str) -> pa.Table:
        return pq.read_table(self.path(task_id)).cast(self.schema)


def task_status(out: str | Path, study: Study, engine: str | None = None) -> dict[str, str]:
    """``{task_id: "ok" | "error"}`` of the study's tasks already committed in ``out``."""
    store = _TaskStore(Path(out), results_schema(study.probe_delays))
    if not store.dir.is_dir():
        return {}
    return store.status(t.task_id for t in study.tasks(engine))


def consolidate(root: Path, tasks: list[Task], schema: pa.Schema) -> tuple[int, int]:
    """Rewrite ``root/results.parquet`` from the task files, in task order.

    Streams the task files into one parquet file (row groups of ~10 000 rows),
    so memory stays flat however large the study.

    Returns
    -------
    (ok, errors) : tuple of int
        Tasks in the file with status ok / error.
    """
    store = _TaskStore(root, schema)
    status = store.status(t.task_id for t in tasks)
    counts = {"ok": 0, "error": 0}

    def write(tmp: Path) -> None:
        with pq.ParquetWriter(tmp, schema) as writer:
            batch: list[pa.Table] = []
            n = 0
            for t in tasks:  # task order: the rows of results.parquet are sorted
                if t.task_id not in status:
                    continue
                table = store.read(t.task_id)
                batch.append(table)
                n += table.num_rows
                counts[status[t.task_id]] += 1
                if n >= 10_000:
                    writer.write_table(pa.concat_tables(batch))
                    batch, n = [], 0
            if batch or not any(counts.values()):
                writer.write_table(pa.concat_tables(batch) if batch else schema.empty_table())

    _atomic_write(root / RESULTS_FILE, write)
    return counts["ok"], counts["error"]


@contextlib.contextmanager
def _locked(root: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``root`` (released by the OS if we are killed)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: no lock
        yield
        return
    try:
        fh = open(root / _LOCK_FILE, "a+")  # noqa: SIM115 - held for the whole run
    except OSError as exc:
        raise _unwritable(root, exc, root / _LOCK_FILE) from None
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RthsInputError(
                f"{root} is in use by another 'rths study' (locked); wait for it or use another --out"
            ) from None
        yield
    finally:
        fh.close()


def read_manifest(root: str | Path) -> dict[str, Any] | None:
    """The manifest of a study directory, or None if there is none (or it is unreadable)."""
    p = Path(root) / MANIFEST_FILE
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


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
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise RthsInputError(f"--workers must be an integer >= 1, got {workers!r}")
    return workers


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
    root = Path(out)
    _require_writable(root)
    schema = results_schema(study.probe_delays)
    store = _TaskStore(root, schema)
    report = StudyReport(root, len(tasks))

    with _locked(root), contextlib.ExitStack() as cleanup:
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
        client = None
        if todo:
            # before the study copy, the manifest or any task file is written
            preflight(engine)
            if scheduler is not None:
                client = _dask_client(scheduler, connect_timeout_s)
                cleanup.callback(_close_client, client)  # also if nothing ever runs
        _atomic_write(root / STUDY_COPY, lambda tmp: tmp.write_text(study.text, encoding="utf-8"))
        # the directory's history of runs (bounded: a manifest stays small)
        runs = list(previous.get("runs", []))[-99:]
        run_record = {
            "study_hash": study.digest,
            "started_utc": started,
            "ended_utc": None,
            "engine": engine,
            "workers": None if scheduler else workers,
            "scheduler": scheduler,
            "limit": limit,
            "tasks_run": 0,
            "status": "running",
        }

        def manifest(state: str, ok: int, errors: int) -> dict[str, Any]:
            return {
                "format": MANIFEST_FORMAT,
                "format_version": MANIFEST_FORMAT_VERSION,
                "study": study.name,
                "study_file": str(study.path.resolve()),
                "study_copy": STUDY_COPY,
                "study_hash": study.digest,
                "task_count": len(tasks),
                "done": ok + errors,
                "ok": ok,
                "errors": errors,
                "pending": len(tasks) - ok - errors,
                "status": state,
                "engine": engine,
                "rths_version": __version__,
                "started_utc": started,
                "ended_utc": None if state == "running" else _now(),
                "results": RESULTS_FILE,
                "runs": runs + [run_record],
            }

        n_ok0 = sum(1 for s in status.values() if s == "ok")
        _write_json(root / MANIFEST_FILE, manifest("running", n_ok0, len(status) - n_ok0))

        state = "interrupted"
        bar = _progress_bar(len(tasks), report.skipped, progress)
        if client is not None:
            results = _dask(todo, client)
        elif workers == 1 or len(todo) <= 1:
            results = _serial(todo, engine)
        else:
            results = _pool(todo, engine, min(workers, len(todo)))
        n_err = 0
        failure: BaseException | None = None
        try:
            for task, rows in results:
                try:
                    store.commit(task, rows)
                except OSError as exc:
                    raise _unwritable(root, exc, store.path(task.task_id)) from None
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


def _unwritable(
    root: Path, exc: OSError | RthsInputError, path: str | os.PathLike
) -> RthsInputError:
    """The error for a study directory that cannot be written, saying what is kept."""
    first = str(exc) if isinstance(exc, RthsInputError) else str(output_error(exc, path, "--out"))
    kept = root / TASKS_DIR
    n = len(list(kept.glob("*.parquet"))) if kept.is_dir() else 0
    if not n:
        return RthsInputError(first)
    return RthsInputError(
        f"{first}; the {n} finished task file(s) in {kept} are kept: make {root} writable "
        "(or copy it elsewhere and use --out COPY) and run the same command to resume"
    )


def _require_writable(root: Path) -> None:
    """Create ``root/tasks`` if needed and check that files can be made there and in ``root``.

    Before any task runs, so that a read-only study directory (resuming from a
    read-only copy, say) is one clear error and nothing is computed only to be
    lost; the task files already there are not touched.
    """
    tasks_dir = root / TASKS_DIR
    try:
        check_writable(root, "--out", directory=True)
        tasks_dir.mkdir(parents=True, exist_ok=True)
        check_writable(tasks_dir, "--out", directory=True)
    except OSError as exc:  # the mkdir
        raise _unwritable(root, exc, tasks_dir) from None
    except RthsInputError as exc:
        raise _unwritable(root, exc, root) from None


def _progress_bar(total: int, initial: int, enabled: bool):
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="task", file=sys.stderr, dynamic_ncols=True)
