"""Studies through lane pools in several processes: ``--engine fmu --lanes L --workers W``.

The rows equal the native engine's and W = 1's (every number, bit for bit); a
partial run resumes; a lane worker process that dies gives its tasks in flight
error rows (and, when none is left, one clear error), and the finished tasks
are kept.

Each lane worker process loads its FMUs and compiles its lane loops as it
starts (several seconds on a loaded machine), hence ``slow``; the study tests
of ``test_lanes_study.py`` go through the same processes on a multi-core
machine (``--workers`` defaults to the CPU count).
"""

from __future__ import annotations

import json
import os
import signal
import textwrap
from functools import partial
from pathlib import Path

import pandas as pd
import pytest
from test_lanes_study import _record

from rths.batch import lanepool as batch_lanes
from rths.cli import main

pytestmark = [pytest.mark.fmu, pytest.mark.procs]  # test tiers: tests/conftest.py

# columns that differ between engines or runs of the same study
_VOLATILE = ["elapsed_s", "engine"]


def _die_after(tasks: dict[int, int], wid: int, sent: int) -> None:
    """A lane worker hook (``batch_lanes._worker_hook``): worker ``wid`` kills itself
    (SIGKILL) once it has sent the rows of ``tasks[wid]`` tasks (0: as its first pass
    starts). Module-level, so that it pickles into the spawned worker processes."""
    if tasks.get(wid) == sent:
        os.kill(os.getpid(), signal.SIGKILL)


def _rows(out: Path) -> pd.DataFrame:
    df = pd.read_parquet(out / "results.parquet")
    return df.drop(columns=_VOLATILE).sort_values(["task_index", "target_pct"])


def _study(out: Path, study: Path, *extra: str) -> int:
    argv = ["study", str(study), "--out", str(out), "--no-progress", *extra]
    return main(argv)


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    """12 tasks: two short records of different lengths x 3 frequencies x 2 specimens."""
    d = tmp_path_factory.mktemp("lane-procs")
    a = _record(d, 3.0, "a", "farfield/2/a")
    b = _record(d, 2.0, "b", "farfield/3/b")
    p = d / "study.toml"
    p.write_text(
        textwrap.dedent(
            f"""
            motions = ["{a}", "{b}"]
            frequencies = [1.0, 1.5, 2.0]
            presets = ["none", "stiffness-moderate"]
            strength_ratios = [4.0]
            targets = [5.0, 10.0]
            max_delay = "20ms"
            probe_delays = ["5ms"]
            """
        ),
        encoding="utf-8",
    )
    return p


@pytest.fixture(scope="module")
def native(study, tmp_path_factory) -> pd.DataFrame:
    out = tmp_path_factory.mktemp("native") / "out"
    assert _study(out, study, "--engine", "native", "--workers", "1") == 0
    rows = _rows(out)
    assert len(rows) == 24 and (rows["status"] == "ok").all()
    assert (~rows["censored"]).sum() > 6  # searches that bracketed, not all censored
    return rows.reset_index(drop=True)


def _same(a: pd.DataFrame, b: pd.DataFrame, **kw) -> None:
    pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True), **kw)


def test_lane_plan_splits_tasks_and_lanes():
    # tasks that fill more than one pool: a pool per process, the tasks shared out
    assert batch_lanes.lane_plan(64, 88, 2) == (2, 44)
    assert batch_lanes.lane_plan(64, 308, 2) == (2, 64)
    assert batch_lanes.lane_plan(3, 12, 2) == (2, 3)
    assert batch_lanes.lane_plan(8, 9, 2) == (2, 5)
    assert batch_lanes.lane_plan(8, 100, 4) == (4, 8)
    # tasks that fit in one pool stay in one process (in this one: W = 1's pool)
    assert batch_lanes.lane_plan(64, 44, 2) == (1, 44)
    assert batch_lanes.lane_plan(64, 1, 2) == (1, 1)
    assert batch_lanes.lane_plan(64, 100, 1) == (1, 64)


@pytest.mark.slow
def test_two_lane_processes_give_the_native_rows(study, native, tmp_path):
    """12 tasks through 2 processes of 3 lanes (lanes restart, tasks fed as others end)."""
    out = {}
    for w in ("1", "2"):
        out[w] = tmp_path / f"fmu-{w}"
        assert _study(out[w], study, "--engine", "fmu", "--lanes", "3", "--workers", w) == 0
        _same(native, _rows(out[w]))
    manifest = json.loads((out["2"] / "manifest.json").read_text())
    assert manifest["runs"][-1]["workers"] == 2 and manifest["runs"][-1]["lanes"] == 3


@pytest.mark.slow
def test_a_partial_run_resumes(study, native, tmp_path):
    out = tmp_path / "fmu"
    args = ("--engine", "fmu", "--lanes", "3", "--workers", "2")
    assert _study(out, study, *args, "--limit", "5") == 0
    assert len(list((out / "tasks").glob("*.parquet"))) == 5
    first = {p.name: p.stat().st_mtime_ns for p in (out / "tasks").glob("*.parquet")}
    assert _study(out, study, *args) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["runs"][-1]["tasks_run"] == 7  # the 5 finished ones were skipped
    # ... and kept as they were
    assert all((out / "tasks" / n).stat().st_mtime_ns == t for n, t in first.items())
    _same(native, _rows(out))


@pytest.mark.slow
def test_a_killed_lane_worker_gives_error_rows_and_keeps_the_rest(
    study, native, tmp_path, monkeypatch
):
    """Worker 0 dies (SIGKILL) after its first task: its tasks in flight get error rows,
    the other process runs the rest; a second run redoes the error rows."""
    out = tmp_path / "fmu"
    args = ("--engine", "fmu", "--lanes", "3", "--workers", "2")
    monkeypatch.setattr(batch_lanes, "_worker_hook", partial(_die_after, {0: 1}))
    assert _study(out, study, *args) == 1  # the study ran, with error rows
    rows = _rows(out).reset_index(drop=True)
    bad = rows[rows["status"] == "error"]
    # worker 0 got 5 of the 12 tasks at the start (3 lanes + 2): 4 were in flight
    assert bad["task_index"].nunique() >= 4
    assert bad["error"].str.contains(r"lane worker process \d+ died \(exit code -9\)").all()
    good = rows["status"] == "ok"
    assert good.sum() >= 12  # tasks of both processes finished and were kept
    # (a column with error rows' None in it is read back as objects)
    _same(native[good], rows[good], check_dtype=False)

    monkeypatch.setattr(batch_lanes, "_worker_hook", None)
    assert _study(out, study, *args) == 0
    _same(native, _rows(out))


@pytest.mark.slow
def test_every_lane_worker_dead_is_one_clear_error(study, native, tmp_path, monkeypatch, capsys):
    """Both workers die before their first run: the 10 tasks they held get error rows,
    the 2 never sent are left, and the study stops with one line (exit 2)."""
    out = tmp_path / "fmu"
    args = ("--engine", "fmu", "--lanes", "3", "--workers", "2")
    monkeypatch.setattr(batch_lanes, "_worker_hook", partial(_die_after, {0: 0, 1: 0}))
    assert _study(out, study, *args) == 2
    err = capsys.readouterr().err
    assert "lane worker processes ended with 2 task(s) left to run" in err
    assert "died (exit code -9)" in err and "Traceback" not in err
    rows = _rows(out)
    assert rows["task_index"].nunique() == 10 and (rows["status"] == "error").all()

    monkeypatch.setattr(batch_lanes, "_worker_hook", None)
    assert _study(out, study, *args) == 0
    _same(native, _rows(out))
