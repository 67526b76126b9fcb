"""Running tasks on a Dask distributed cluster (``rths study --scheduler``).

The address is checked (:func:`check_scheduler_address`) before anything
runs; connecting, the handshake included, has a deadline
(:func:`_probe_scheduler`). Results come back to this process, which writes
them, so the workers need no shared file system.

Tasks go to the cluster in *batches* (:func:`dask_batches`): on the ``fmu``
engine with lanes L > 1, each batch of lane tasks runs in its worker through
that process's lane pool (:func:`rths.batch.lanepool.run_tasks_lanes`, the
local lane workers' code; the pool's lane FMUs are loaded and compiled once
per worker process and pool size, and their build is cached on disk by
content, so workers on one machine share it); other tasks go one per batch
(:func:`rths.batch.tasks.run_task`). Each task's rows come back as it ends
(a ``distributed.Queue``; :func:`_send`), and this process commits them as
today, so a batch in flight when the study is killed loses only its
unfinished tasks.
"""

from __future__ import annotations

import asyncio
import contextlib
import pickle
import time
import uuid
from collections import deque
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any, NamedTuple
from urllib.parse import urlsplit

from ..errors import RthsInputError
from .lanepool import _record_seconds, lane_capable, lane_preflight, run_tasks_lanes
from .local import _QUEUE_PER_WORKER
from .study import Task
from .tasks import error_rows, run_task

__all__ = ["DASK_CONNECT_TIMEOUT_S", "Batch", "check_scheduler_address", "dask_batches"]

#: How long to try to reach a Dask scheduler before giving up [s] (default of
#: ``run_study(connect_timeout_s=...)``, ``rths study --scheduler-timeout``).
DASK_CONNECT_TIMEOUT_S = 5.0


def check_scheduler_address(address: str) -> str:
    """Return ``address`` if it is a Dask scheduler address ``tcp://HOST:PORT``, else raise.

    Checked before anything runs, so that a mistyped address is one line at
    once rather than an error from deep inside distributed after its retries.

    Raises
    ------
    RthsInputError
        The scheme is not ``tcp``, or the host or the port (1-65535) is missing.
    """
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
    from distributed.comm import connect  # lazy: distributed (~0.3 s), only with --scheduler

    async def probe() -> None:
        comm = await asyncio.wait_for(connect(address, timeout=timeout_s), timeout_s)
        await comm.close()

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="rths-probe") as ex:
        ex.submit(asyncio.run, probe()).result()


def _dask_client(address: str, timeout_s: float):
    """A distributed Client of the scheduler at ``address``, or a one-line error."""
    try:
        from distributed import Client  # lazy: distributed (~0.3 s), only with --scheduler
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


def _slots(client) -> int:
    """The cluster's worker threads: the tasks (or batches) it runs at once."""
    return max(1, sum(client.nthreads().values()))


# --------------------------------------------------------------------------
# Batches: what one Dask future runs
# --------------------------------------------------------------------------
#: A batch of lane tasks holds up to this many pools' worth of tasks: enough that
#: the end of a batch (lanes idle while its longest search finishes) is a small part
#: of it, few enough that a killed worker loses little and progress keeps moving.
_BATCH_POOLS = 4


class Batch(NamedTuple):
    """The tasks one Dask future runs, and the lanes of the worker's pool (1: none)."""

    tasks: list[Task]
    lanes: int


def dask_batches(tasks: list[Task], lanes: int, slots: int) -> list[Batch]:
    """How ``tasks`` go to a Dask cluster of ``slots`` worker threads.

    On the ``fmu`` engine with ``lanes`` L > 1, the lane tasks
    (:func:`rths.batch.lanepool.lane_capable`) of each dt make batches for a lane
    pool of P = min(L, ⌈n / slots⌉) lanes: at least min(slots, n) batches (a
    small study keeps every worker busy), each of at most
    :data:`_BATCH_POOLS` × P tasks (memory and the work a killed worker loses
    stay bounded). Tasks are dealt longest record first, in turn to the
    batches, so that each batch has its share of the long records (the critical
    path of a pool). Every other task is a batch of its own, without lanes.
    """
    capable = [t for t in tasks if lanes > 1 and t.engine == "fmu" and lane_capable(t)]
    seconds = _record_seconds(capable)
    by_dt: dict[float, list[Task]] = {}
    for t in capable:
        by_dt.setdefault(t.dt, []).append(t)
    batches: list[Batch] = []
    for group in by_dt.values():
        group.sort(key=lambda t: -seconds[t.motion.spec] / t.dt)  # stable: task order
        n = len(group)
        pool = min(lanes, -(-n // slots))
        count = max(min(slots, n), -(-n // (_BATCH_POOLS * pool)))
        batches += [Batch(group[i::count], pool) for i in range(count)]
    lane_ids = {id(t) for t in capable}
    batches += [Batch([t], 1) for t in tasks if id(t) not in lane_ids]
    return batches


def dask_preflight(batches: list[Batch]) -> None:
    """Build (or find) the lane FMUs of the batches' pools here, before any batch runs.

    Workers on this machine then find them in the cache rather than race to
    build them; each worker process loads its pool (and its compiled lane
    loops) at its first batch.
    """
    for pool in sorted({b.lanes for b in batches if b.lanes > 1}):
        lane_preflight(pool, run=False)


def run_batch(batch: Batch, outbox: str | None = None, tag: str = "") -> list[list[dict]]:
    """In a Dask worker: the rows of each task of ``batch``, in its order.

    Lane batches run through this process's lane pool (cached by
    :func:`rths.fmi.lanemaster.get_lane_system`, built at its first use), exactly
    as a local lane worker runs them. With ``outbox`` (the name of a
    ``distributed.Queue``), each task's rows are also sent there as it ends
    (:func:`_send`), so that the study commits them before the batch ends.
    """
    if batch.lanes == 1:
        results: Iterator = ((t, run_task(t)) for t in batch.tasks)
    else:
        results = run_tasks_lanes(batch.tasks, batch.lanes, shrink=False)
    position = {id(t): i for i, t in enumerate(batch.tasks)}
    rows: list[list[dict]] = [[] for _ in batch.tasks]
    for t, r in results:
        rows[position[id(t)]] = r
        _send(outbox, tag, position[id(t)], r)
    return rows


def _send(outbox: str | None, tag: str, i: int, rows: list[dict]) -> None:
    """Put a finished task's rows (task ``i`` of the batch ``tag``) in the queue ``outbox``."""
    if outbox is None:
        return
    from distributed import Queue, get_client  # lazy: distributed, only in a Dask worker

    # pickled: a queue carries msgpack data, and rows hold numpy scalars. put
    # returns once the scheduler holds the item, so before the batch ends.
    # Closed after: the scheduler drops the queue when the study closes it too.
    queue = Queue(outbox, client=get_client())
    try:
        queue.put([tag, i, pickle.dumps(rows)])
    finally:
        queue.close()


#: How long the study waits, when no rows came and no batch ended, before it looks again [s].
_POLL_S = 0.05


def _dask(batches: list[Batch], client) -> Iterator[tuple[Task, list[dict]]]:
    """Run ``batches`` on the cluster; yield (task, rows) of each task as it ends.

    Each task's rows come as it ends in its worker (a queue, :func:`_send`), or
    with its batch's result. A batch that fails as a whole (a worker killed too
    often: ``KilledWorker``) runs its tasks not yet done again one per batch,
    so that the task that kills its worker is known and recorded as an error,
    the others run (as the local pool does).
    """
    from distributed import Queue  # lazy: distributed (~0.3 s), only with --scheduler

    outbox = f"rths-rows-{uuid.uuid4().hex}"
    queue = Queue(outbox, client=client)
    # key -> (future, batch, positions of the tasks whose rows were yielded)
    inflight: dict[str, tuple[Any, Batch, set[int]]] = {}
    try:
        window = _QUEUE_PER_WORKER * _slots(client)
        todo = deque(batches)

        def submit() -> None:
            b = todo.popleft()
            # pure=False and a fresh key: a re-run recomputes, never reuses a cached result
            key = f"rths-task-{b.tasks[0].task_id}-{uuid.uuid4().hex[:12]}"
            # a task alone has its rows in its result: only a batch of several sends them
            sends = outbox if len(b.tasks) > 1 else None
            fut = client.submit(run_batch, b, sends, key, pure=False, key=key)
            inflight[key] = (fut, b, set())

        while todo or inflight:
            while todo and len(inflight) < window:
                submit()
            # the batches that ended, then the rows sent: all that an ended batch sent
            ended = [k for k, (f, _, _) in inflight.items() if f.done()]
            items = queue.get(batch=True)
            if not ended and not items:
                # (not a get with a timeout: the scheduler logs each one that expires)
                time.sleep(_POLL_S)
            for key, i, blob in items:
                entry = inflight.get(key)
                if entry is None or i in entry[2]:  # its batch ended, or sent twice (retried)
                    continue
                entry[2].add(i)
                yield entry[1].tasks[i], pickle.loads(blob)
            for key in ended:
                yield from _ended(*inflight.pop(key), todo)
    finally:
        with contextlib.suppress(Exception):
            if inflight:  # interrupted: do not leave work running on the cluster
                client.cancel([f for f, _, _ in inflight.values()], force=True)
        with contextlib.suppress(Exception):
            queue.close()
        _close_client(client)


def _ended(fut, b: Batch, sent: set[int], todo: deque) -> Iterator[tuple[Task, list[dict]]]:
    """(task, rows) of the tasks of the ended batch ``b`` not yet yielded (``sent``).

    A batch that failed queues its tasks not yet done in ``todo``, one per batch
    (a batch of one that failed: its task's error rows).
    """
    left = [i for i in range(len(b.tasks)) if i not in sent]
    try:
        rows = fut.result()
    except Exception as exc:  # KilledWorker, or the batch could not run remotely
        if len(b.tasks) > 1:  # each task again on its own: the culprit is known
            todo.extendleft(Batch([b.tasks[i]], b.lanes) for i in reversed(left))
        elif left:
            yield b.tasks[0], error_rows(b.tasks[0], f"{type(exc).__name__}: {exc}")
        return
    finally:
        fut.release()
    for i in left:
        yield b.tasks[i], rows[i]
