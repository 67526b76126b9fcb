"""Running tasks on this machine: in this process, or in a ``spawn`` process pool.

Pool workers ignore SIGINT (the parent handles Ctrl-C once), exit when their
parent dies (:func:`_exit_with_parent`, polled every :data:`PARENT_POLL_S`),
and a worker that dies breaks the pool: it is rebuilt and the tasks that were
running are retried one at a time, so that the task that kills its worker is
identified and recorded as an error (:func:`_pool`).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from .study import Task
from .tasks import _warm_up, error_rows, run_task

__all__ = ["PARENT_POLL_S"]

#: How often a pool worker checks that the process that started it is alive [s].
PARENT_POLL_S = 0.5

# Tasks submitted ahead per worker: enough to keep workers busy while the
# parent writes results, few enough that Ctrl-C cancels almost everything.
_QUEUE_PER_WORKER = 2


# --------------------------------------------------------------------------
# Backends: iterate (task, rows) as tasks finish
# --------------------------------------------------------------------------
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
        _release_semaphores()
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                _release_semaphores()
                os._exit(1)

    threading.Thread(target=watch, name="rths-parent-watch", daemon=True).start()


def _release_semaphores() -> None:
    """Unlink the named semaphores this process holds and unregister them, for a dead parent.

    A spawn pool's queues are named POSIX semaphores that the parent registers
    with the multiprocessing resource tracker and unregisters when it closes
    the pool. Killed (``kill -9``), it never does, and the tracker, once the
    last worker is gone, unlinks them itself with a "leaked semaphore objects"
    warning on the terminal. A worker that outlives its parent does the
    parent's part instead. Of several workers, the one whose ``sem_unlink``
    succeeds unregisters the name: the tracker hears each name once (a second
    unregister would print its traceback).
    """
    import _multiprocessing
    import gc
    from multiprocessing import resource_tracker, synchronize

    for obj in gc.get_objects():
        if not isinstance(obj, synchronize.SemLock):
            continue
        name = getattr(getattr(obj, "_semlock", None), "name", None)
        if not name:
            continue
        try:
            _multiprocessing.sem_unlink(name)
        except OSError:
            continue  # unlinked by another worker, which unregisters it
        with contextlib.suppress(Exception):
            resource_tracker.unregister(name, "semaphore")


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
