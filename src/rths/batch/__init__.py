"""Batches of runs: the study file (schema, tasks) and running it (backends, store).

``study``
    the study TOML schema, its validation and its expansion into tasks.
``orchestration``
    running a study's tasks (serial, process pool, Dask), and storing each
    task's rows (``_TaskStore``) into the Parquet results.
"""
