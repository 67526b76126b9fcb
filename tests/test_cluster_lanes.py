"""Dask workers with lane pools: ``rths study --scheduler`` through the FMU engine.

A real cluster (a ``distributed`` scheduler and two worker processes on
loopback) started by the test; rows equal a local native run's bit for bit.
"""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pandas as pd
import pytest

from rths.batch import cluster
from rths.batch.cluster import Batch, dask_batches
from rths.batch.study import load_study
from rths.batch.tasks import run_task
from rths.cli import main

# 2 records x 2 presets x 2 frequencies = 8 critical-delay tasks (one component each)
STUDY = """
name = "cluster-lanes"
motions = ["farfield/2/a,farfield/3/a"]
frequencies = [1.0, 2.0]
presets = ["none", "strength-moderate"]
strength_ratios = [4.0]
targets = [5.0, 10.0]
max_delay = "20ms"
probe_delays = ["5ms"]
"""

# Columns that differ between a native and an fmu run of the same tasks.
_VOLATILE = ["elapsed_s", "engine"]


@pytest.fixture(scope="module")
def study_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("cluster_lanes") / "study.toml"
    p.write_text(textwrap.dedent(STUDY), encoding="utf-8")
    return p


def _run(*argv: str) -> int:
    return main(["study", *argv, "--no-progress"])


def _results(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "results.parquet")


def _batches(study_file: Path, engine: str, lanes: int, slots: int) -> list[Batch]:
    return dask_batches(load_study(study_file).tasks(engine), lanes, slots)


@pytest.mark.parametrize(("lanes", "slots", "count", "pool"), [(64, 2, 2, 4), (2, 2, 2, 2)])
def test_lane_batches_share_the_tasks_out(study_file, lanes, slots, count, pool):
    batches = _batches(study_file, "fmu", lanes, slots)
    tasks = load_study(study_file).tasks("fmu")
    assert len(batches) == count and {b.lanes for b in batches} == {pool}
    got = sorted(t.index for b in batches for t in b.tasks)
    assert got == sorted(t.index for t in tasks)  # every task once
    assert all(len(b.tasks) <= cluster._BATCH_POOLS * pool for b in batches)


def test_a_batch_holds_at_most_a_few_pools(study_file, monkeypatch):
    # one slot, pools of 2 lanes: one batch of 8 = 4 pools' worth; 2 of 4 at 2 pools
    assert [len(b.tasks) for b in _batches(study_file, "fmu", 2, 1)] == [8]
    monkeypatch.setattr(cluster, "_BATCH_POOLS", 2)
    batches = _batches(study_file, "fmu", 2, 1)
    assert [len(b.tasks) for b in batches] == [4, 4] and {b.lanes for b in batches} == {2}


def test_native_tasks_go_one_by_one(study_file):
    batches = _batches(study_file, "native", 1, 2)
    assert [len(b.tasks) for b in batches] == [1] * 8 and {b.lanes for b in batches} == {1}
    assert [b.tasks[0].index for b in batches] == list(range(8))


def _lane_pools() -> list[int]:
    """In a worker: the lanes of the lane pools this process holds."""
    from rths.fmi import lanemaster

    return sorted(key[1] for key in lanemaster._SYSTEMS)


@pytest.mark.procs
@pytest.mark.fmu
def test_dask_workers_run_lane_pools_with_native_rows(study_file, tmp_path):
    distributed = pytest.importorskip("distributed")
    native = tmp_path / "native"
    assert _run(str(study_file), "--out", str(native), "--workers", "1", "--engine", "native") == 0
    out = tmp_path / "dask"
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
    ) as cluster:
        # no --engine: with --scheduler too, the default is the fmu engine
        code = _run(str(study_file), "--out", str(out), "--scheduler", cluster.scheduler_address)
        with distributed.Client(cluster.scheduler_address, set_as_default=False) as client:
            pools = client.run(_lane_pools)
    assert code == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["engine"] == "fmu" and manifest["runs"][-1]["lanes"] == 64
    assert manifest["runs"][-1]["scheduler"] == cluster.scheduler_address
    # each worker ran its batch (4 tasks) through a lane pool of 4 lanes
    assert sorted(pools.values()) == [[4], [4]]
    a, b = _results(native), _results(out)
    assert len(a) == 16 and set(b["engine"]) == {"fmu"}
    pd.testing.assert_frame_equal(
        a.drop(columns=_VOLATILE).reset_index(drop=True),
        b.drop(columns=_VOLATILE).reset_index(drop=True),
        check_exact=True,
    )


_RUNS: list[int] = []  # the tasks _fail_with_the_culprit ran, by index


def _fail_with_the_culprit(batch: Batch, outbox: str | None = None, tag: str = "") -> list:
    """A ``run_batch`` whose worker "dies" at task 1; the rows before it were sent."""
    rows = []
    for i, t in enumerate(batch.tasks):
        if t.index == 1:
            raise RuntimeError("the worker died")
        _RUNS.append(t.index)
        rows.append(run_task(t))
        cluster._send(outbox, tag, i, rows[-1])
    return rows


@pytest.mark.procs
def test_a_failed_batch_runs_again_task_by_task(study_file, monkeypatch):
    distributed = pytest.importorskip("distributed")
    tasks = load_study(study_file).tasks("native")[:4]
    # workers in this process (threads), so that they run the patched run_batch
    monkeypatch.setattr(cluster, "run_batch", _fail_with_the_culprit)
    _RUNS.clear()
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as lc:
        client = distributed.Client(lc, set_as_default=False)
        got = list(cluster._dask([Batch(tasks[:3], 2), Batch(tasks[3:], 2)], client))
        assert not lc.scheduler.extensions["queues"].queues  # the rows' queue is gone
    # task 0's rows came as it ended, and it is not run again with the others
    assert sorted(t.index for t, _ in got) == [0, 1, 2, 3] and sorted(_RUNS) == [0, 2, 3]
    rows = {t.index: r for t, r in got}
    assert rows[1][0]["status"] == "error" and "the worker died" in rows[1][0]["error"]
    for t in (tasks[0], tasks[2], tasks[3]):
        assert _numbers(rows[t.index]) == _numbers(run_task(t))


def _numbers(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in _VOLATILE} for r in rows]
