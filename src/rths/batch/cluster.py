"""Running tasks on a Dask distributed cluster (``rths study --scheduler``).

The address is checked (:func:`check_scheduler_address`) before anything
runs; connecting, the handshake included, has a deadline
(:func:`_probe_scheduler`). Results come back to this process, which writes
them, so the workers need no shared file system.
"""

from __future__ import annotations

import asyncio
import contextlib
import uuid
from collections import deque
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import Any
from urllib.parse import urlsplit

from ..errors import RthsInputError
from .local import _QUEUE_PER_WORKER
from .study import Task
from .tasks import error_rows, run_task

__all__ = ["DASK_CONNECT_TIMEOUT_S", "check_scheduler_address"]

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


def _dask(tasks: list[Task], client) -> Iterator[tuple[Task, list[dict]]]:
    from distributed import as_completed  # lazy: distributed (~0.3 s), only with --scheduler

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
