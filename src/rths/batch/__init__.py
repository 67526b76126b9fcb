"""Batches of runs: the study file (schema, tasks) and running it (backends, store).

``study``
    the study file: its keys as one table, their validation (``parse_study``).
``studytypes``
    the typed study and its expansion into tasks, task ids.
``orchestration``
    :func:`~rths.batch.orchestration.run_study`: running a study's tasks,
    resumable (and the names callers import).
``schema``
    the columns of ``results.parquet``.
``tasks``
    one task, run in a worker (``run_task``), its error rows, the FMU preflight.
``local``
    this process, or a ``spawn`` process pool whose workers die with their parent.
``lanepool``
    a study's tasks through lane pools: the lane worker processes.
``cluster``
    a Dask distributed cluster (``--scheduler``).
``store``
    the study directory: one Parquet file per task (``_TaskStore``), the
    consolidated results, the manifest, the lock.
"""
