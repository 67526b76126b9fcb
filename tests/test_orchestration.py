"""Running studies: tasks, storage, resume, SIGKILL, errors, local pool vs Dask."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pyarrow.parquet as pq
import pytest

from rths import __version__, stats
from rths.batch import orchestration
from rths.batch.study import load_study
from rths.cli import main

SMOKE = Path(__file__).resolve().parents[1] / "orchestration" / "studies" / "smoke.toml"

# Two far-field records (4 motions, 20-40 s each) x 2 presets: ~1 s of work.
TINY = """
name = "tiny"
motions = ["farfield/2,farfield/3"]
frequencies = [1.0]
presets = ["none", "strength-moderate"]
strength_ratios = [4.0]
targets = [5.0, 10.0]
max_delay = "20ms"
probe_delays = ["5ms"]
"""

# Columns that legitimately differ between two runs of the same study.
_VOLATILE = ["elapsed_s"]


def _write(d: Path, text: str, name: str = "study.toml") -> Path:
    d.mkdir(parents=True, exist_ok=True)
    p = d / name
    p.write_text(textwrap.dedent(text), encoding="utf-8")
    return p


def _results(out: Path) -> pd.DataFrame:
    return pd.read_parquet(out / "results.parquet")


def _same_numbers(a: pd.DataFrame, b: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(
        a.drop(columns=_VOLATILE).reset_index(drop=True),
        b.drop(columns=_VOLATILE).reset_index(drop=True),
        check_exact=True,
    )


def _run(*argv: str) -> int:
    return main(["study", *argv, "--no-progress"])


def _interactive_signals() -> None:
    # Ctrl-C as in a terminal: a test run started in the background (no job control)
    # inherits SIGINT ignored, and Python keeps an ignored SIGINT ignored
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _cli(*argv: str, **kw) -> subprocess.Popen:
    """``python -m rths study ...`` in its own process group (killed as a whole)."""
    return subprocess.Popen(
        [sys.executable, "-m", "rths", "study", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        preexec_fn=_interactive_signals,
        **kw,
    )


def _task_files(out: Path) -> list[Path]:
    d = out / "tasks"
    return sorted(d.glob("*.parquet")) if d.is_dir() else []


def _wait_for_tasks(proc: subprocess.Popen, out: Path, n: int, timeout: float = 60.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        k = len(_task_files(out))
        if k >= n:
            return k
        if proc.poll() is not None:
            pytest.fail(f"rths study ended early ({proc.returncode}): {proc.stderr.read()}")
        time.sleep(0.01)
    proc.kill()
    pytest.fail("no task finished in time")


@pytest.fixture(scope="session")
def tiny_study(tmp_path_factory) -> Path:
    return _write(tmp_path_factory.mktemp("tiny"), TINY)


@pytest.fixture(scope="session")
def tiny_reference(tiny_study, tmp_path_factory) -> pd.DataFrame:
    """The tiny study run in this process (workers = 1) on the native engine."""
    out = tmp_path_factory.mktemp("tiny_ref") / "out"
    assert _run(str(tiny_study), "--out", str(out), "--workers", "1", "--engine", "native") == 0
    return _results(out)


# --------------------------------------------------------------------------
# One task
# --------------------------------------------------------------------------
def test_run_task_rows_have_the_results_schema(tiny_study):
    study = load_study(tiny_study)
    task = study.tasks()[0]
    rows = orchestration.run_task(task)
    assert [r["target_pct"] for r in rows] == [5.0, 10.0]
    schema = orchestration.results_schema(study.probe_delays)
    r5, r10 = rows
    assert set(r10) == set(schema.names)
    assert r10["status"] == "ok" and r10["error"] is None
    assert r10["record_id"] == "farfield/2/a" and r10["record"] == 2 and r10["component"] == "a"
    assert r10["component_name"] == "LOS000" and r10["rsn"] == 960
    assert r10["event"] and r10["station"] and r10["pga_g"] > 0
    assert r10["engine"] == "native" and r10["rths_version"] == __version__
    assert 0 < r5["critical_delay_s"] < r10["critical_delay_s"] < 0.02
    assert not r10["censored"]
    assert r10["max_error_at_critical_pct"] == pytest.approx(10.0, rel=0.02)
    assert r10["ductility"] > 1 and r10["ductility_at_critical"] > 0
    assert r10["resolved_yield_displacement"] == pytest.approx(
        r10["exact_peak_displacement"] / r10["ductility"]
    )
    assert r10["strength_ratio"] == 4.0 and r10["yield_displacement"] is None
    # the error at 5 ms lies between the targets bracketing it
    assert r10["max_error_pct_at_5ms"] == r5["max_error_pct_at_5ms"]
    assert (r5["critical_delay_s"] < 0.005) == (r10["max_error_pct_at_5ms"] > 5.0)
    assert r10["elapsed_s"] > 0 and r10["n_runs"] > 3


def test_censored_rows_carry_the_bound(tmp_path):
    study = load_study(
        _write(
            tmp_path,
            """
            motions = ["farfield/2/a"]
            frequencies = [1.0]
            presets = ["none"]
            strength_ratios = [4.0]
            targets = [50.0]
            max_delay = "2ms"
            """,
        )
    )
    (row,) = orchestration.run_task(study.tasks()[0])
    assert row["status"] == "ok" and row["censored"] is True
    assert row["critical_delay_s"] == pytest.approx(0.002)


# --------------------------------------------------------------------------
# End to end
# --------------------------------------------------------------------------
@pytest.mark.procs
def test_smoke_study_end_to_end_with_two_workers(tmp_path):
    out = tmp_path / "smoke"
    t0 = time.perf_counter()
    assert _run(str(SMOKE), "--out", str(out), "--workers", "2") == 0
    assert time.perf_counter() - t0 < 60
    df = _results(out)
    assert len(df) == 16 and (df["status"] == "ok").all()
    assert list(df["task_index"]) == list(range(16))  # rows in task order
    assert df["task_id"].is_unique
    assert set(df["preset"]) == {"none", "strength-moderate"}
    assert df["record_id"].nunique() == 8
    assert ((df["critical_delay_s"] > 0) & (df["critical_delay_s"] <= 0.05)).all()
    assert {"max_error_pct_at_5ms", "max_error_pct_at_10ms"} <= set(df.columns)
    # the schema stats.load_results expects
    rows, excluded = stats.load_results(out)
    assert len(rows) == 16 and excluded == {"status_not_ok": 0, "no_critical_delay": 0}
    assert stats.cluster_keys(rows).nunique() == 4
    manifest = json.loads((out / "manifest.json").read_text())
    study = load_study(SMOKE)
    assert manifest["study_hash"] == study.digest
    assert manifest["task_count"] == 16 and manifest["done"] == 16 and manifest["errors"] == 0
    assert manifest["status"] == "complete" and manifest["engine"] == "native"
    assert manifest["rths_version"] == __version__
    assert manifest["started_utc"] <= manifest["ended_utc"]
    assert (out / "study.toml").read_text() == SMOKE.read_text()
    assert len(_task_files(out)) == 16
    assert not list((out / "tasks").glob("*.tmp-*"))


@pytest.mark.procs
def test_one_vs_two_workers_identical(tiny_study, tiny_reference, tmp_path):
    out = tmp_path / "two"
    assert _run(str(tiny_study), "--out", str(out), "--workers", "2", "--engine", "native") == 0
    _same_numbers(tiny_reference, _results(out))
    assert len(tiny_reference) == 8 * 2 // 2 * 2  # 8 tasks x 2 targets
    assert list(tiny_reference["target_pct"][:2]) == [5.0, 10.0]


@pytest.mark.procs
def test_resume_skips_finished_tasks(tiny_study, tiny_reference, tmp_path, capsys):
    out = tmp_path / "resume"
    assert (
        _run(
            str(tiny_study),
            "--out",
            str(out),
            "--engine",
            "native",
            "--workers",
            "1",
            "--limit",
            "3",
        )
        == 0
    )
    first = {p.name: p.stat().st_mtime_ns for p in _task_files(out)}
    assert len(first) == 3
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "incomplete" and manifest["done"] == 3
    assert manifest["pending"] == 5
    assert len(_results(out)) == 6  # partial results are consolidated too
    capsys.readouterr()
    assert _run(str(tiny_study), "--out", str(out), "--engine", "native", "--workers", "2") == 0
    assert "3 already done, 5 run" in capsys.readouterr().out
    files = {p.name: p.stat().st_mtime_ns for p in _task_files(out)}
    assert len(files) == 8
    assert all(files[name] == mtime for name, mtime in first.items())  # not rewritten
    _same_numbers(tiny_reference, _results(out))
    # a third run has nothing to do and changes nothing
    assert _run(str(tiny_study), "--out", str(out), "--engine", "native") == 0
    assert "8 already done, 0 run" in capsys.readouterr().out
    _same_numbers(tiny_reference, _results(out))
    manifest = json.loads((out / "manifest.json").read_text())
    assert [r["tasks_run"] for r in manifest["runs"]] == [3, 5, 0]


@pytest.mark.fmu
def test_extending_a_study_reuses_its_finished_tasks(tiny_study, tmp_path, capsys):
    out = tmp_path / "grow"
    small = _write(tmp_path, TINY.replace('["none", "strength-moderate"]', '["none"]'), "a.toml")
    assert _run(str(small), "--out", str(out), "--workers", "1") == 0
    capsys.readouterr()
    assert _run(str(tiny_study), "--out", str(out), "--workers", "1") == 0
    assert "4 already done, 4 run" in capsys.readouterr().out
    assert len(_results(out)) == 16


def test_dry_run(tiny_study, tmp_path, capsys):
    out = tmp_path / "dry"
    assert _run(str(tiny_study), "--out", str(out), "--dry-run") == 0
    first, second = capsys.readouterr().out.splitlines()
    assert "8 tasks (4 motions;" in first and "0 done" in second  # the count comes first
    assert not out.exists()


# --------------------------------------------------------------------------
# Failures
# --------------------------------------------------------------------------
@pytest.mark.fmu
def test_a_failing_task_is_recorded_and_the_study_goes_on(tmp_path, capsys):
    (tmp_path / "bad.txt").write_text("0.0, 0.1\n0.01, 0.2\n0.02, not-a-number\n")
    study = _write(
        tmp_path,
        """
        motions = ["farfield/2/a", "bad.txt", "farfield/2/b"]
        frequencies = [1.0]
        presets = ["none"]
        strength_ratios = [4.0]
        max_delay = "20ms"
        """,
    )
    out = tmp_path / "out"
    assert _run(str(study), "--out", str(out), "--workers", "2") == 1
    captured = capsys.readouterr()
    assert "2 ok, 1 errors" in captured.out and "bad.txt" in captured.err
    df = _results(out)
    assert list(df["status"]) == ["ok", "error", "ok"]
    bad = df.iloc[1]
    assert bad["record_id"] == "bad.txt" and "line 3" in bad["error"]
    assert "RthsInputError" in bad["error"] and math.isnan(bad["critical_delay_s"])
    assert df.loc[[0, 2], "error"].isna().all()
    assert json.loads((out / "manifest.json").read_text())["errors"] == 1
    rows, excluded = stats.load_results(out)
    assert len(rows) == 2 and excluded["status_not_ok"] == 1
    # Errored tasks are retried on a re-run (here: once the file is fixed).
    (tmp_path / "bad.txt").write_text("0.0, 0.0\n0.01, 0.2\n0.02, -0.1\n0.03, 0.0\n")
    study2 = load_study(study)  # the file's content is an input: new id
    assert study2.tasks()[1].task_id != df["task_id"][1]
    assert _run(str(study), "--out", str(out), "--workers", "1") == 0
    assert "2 already done, 1 run" in capsys.readouterr().out
    assert list(_results(out)["status"]) == ["ok", "ok", "ok"]


@pytest.mark.fmu
def test_errored_tasks_are_retried(tmp_path, capsys):
    # A strength ratio on a zero motion cannot be resolved: a deterministic error.
    (tmp_path / "zero.txt").write_text("0.0, 0.0\n0.01, 0.0\n0.02, 0.0\n")
    study = _write(
        tmp_path,
        """
        motions = ["zero.txt"]
        frequencies = [1.0]
        presets = ["none"]
        strength_ratios = [4.0]
        """,
    )
    out = tmp_path / "out"
    assert _run(str(study), "--out", str(out), "--workers", "1") == 1
    assert _run(str(study), "--out", str(out), "--workers", "1") == 1
    assert "0 already done, 1 run" in capsys.readouterr().out
    (row,) = _results(out).to_dict("records")
    assert row["status"] == "error" and "zero" in row["error"]


def _crash_in_task_2(task):
    """Kill the worker process in the task with index 2, as a crash inside an FMU would."""
    if task.index == 2:
        os._exit(3)
    return orchestration.run_task(task)


@pytest.mark.procs
def test_a_task_that_kills_its_worker_is_isolated_and_recorded(tiny_study, tiny_reference):
    tasks = load_study(tiny_study).tasks()
    got = {t.index: rows for t, rows in orchestration._pool(tasks, "native", 2, _crash_in_task_2)}
    assert sorted(got) == list(range(len(tasks)))  # every task once
    assert [r["status"] for r in got[2]] == ["error", "error"]
    assert "worker process died" in got[2][0]["error"]
    ok = pd.DataFrame([r for i in sorted(got) if i != 2 for r in got[i]])
    ref = tiny_reference[tiny_reference["task_index"] != 2]
    _same_numbers(ref, ok[list(ref.columns)].astype(ref.dtypes.to_dict()))


@pytest.mark.fmu
def test_resuming_with_another_engine_is_refused(tiny_study, tmp_path, capsys):
    out = tmp_path / "eng"
    # the file says no engine: rths study's default, the FMUs (through a lane pool)
    assert _run(str(tiny_study), "--out", str(out), "--workers", "1", "--limit", "1") == 0
    assert json.loads((out / "manifest.json").read_text())["engine"] == "fmu"
    assert _run(str(tiny_study), "--out", str(out), "--engine", "native") == 2
    assert "fmu engine" in capsys.readouterr().err


@pytest.mark.fmu
def test_a_locked_directory_is_refused(tiny_study, tmp_path, capsys):
    out = tmp_path / "locked"
    out.mkdir()
    with orchestration._locked(out):
        assert _run(str(tiny_study), "--out", str(out), "--workers", "1") == 2
    assert "in use by another" in capsys.readouterr().err
    assert _run(str(tiny_study), "--out", str(out), "--workers", "1", "--limit", "1") == 0


def test_bad_options(tiny_study, tmp_path, capsys):
    assert _run(str(tiny_study), "--out", str(tmp_path / "o"), "--workers", "0") == 2
    assert _run(str(tiny_study), "--out", str(tmp_path / "o"), "--limit", "-1") == 2
    assert _run(str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")) == 2
    assert "study file not found" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # argparse: --workers and --scheduler exclude each other
        main(["study", str(tiny_study), "--out", "x", "--workers", "2", "--scheduler", "tcp://a:1"])


# --------------------------------------------------------------------------
# Interruptions: SIGKILL loses nothing finished; Ctrl-C / SIGTERM stop cleanly
# --------------------------------------------------------------------------
# 88 tasks of ~0.06 s (Table 2 presets): ~3 s on two workers, long enough that a
# signal sent after the first tasks always lands mid-study
KILL_STUDY = """
name = "kill"
motions = ["farfield"]
frequencies = [1.0]
presets = ["none", "strength-moderate"]
strength_ratios = [4.0]
max_delay = "30ms"
"""


@pytest.fixture(scope="module")
def kill_reference(tmp_path_factory) -> tuple[Path, pd.DataFrame]:
    d = tmp_path_factory.mktemp("kill_ref")
    study = _write(d, KILL_STUDY)
    assert _run(str(study), "--out", str(d / "out"), "--workers", "2") == 0
    return study, _results(d / "out")


def _check_task_files(out: Path) -> None:
    for p in _task_files(out):
        table = pq.read_table(p)  # every committed file is complete
        assert table.num_rows == 1 and table.column("task_id")[0].as_py() == p.stem


@pytest.mark.procs
def test_sigkill_mid_study_loses_no_finished_task(kill_reference, tmp_path):
    study, reference = kill_reference
    out = tmp_path / "out"
    proc = _cli(str(study), "--out", str(out), "--workers", "2")
    _wait_for_tasks(proc, out, 3)
    os.killpg(proc.pid, signal.SIGKILL)  # the parent and its workers, at once
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    done = {p.stem for p in _task_files(out)}
    assert 3 <= len(done) < len(reference), "the study finished before the kill"
    _check_task_files(out)
    manifest = json.loads((out / "manifest.json").read_text())  # never half-written
    assert manifest["status"] == "running"
    # the re-run completes, reusing the finished tasks, without duplicates
    rerun = _cli(str(study), "--out", str(out), "--workers", "2")
    stdout, stderr = rerun.communicate(timeout=120)
    assert rerun.returncode == 0, stderr
    assert f"{len(done)} already done, {len(reference) - len(done)} run" in stdout
    df = _results(out)
    assert df["task_id"].is_unique and len(df) == len(reference)
    _same_numbers(reference, df)
    assert not list((out / "tasks").glob("*.tmp-*"))
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"


@pytest.mark.procs
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_stops_cleanly_and_keeps_finished_tasks(kill_reference, tmp_path, signum):
    study, reference = kill_reference
    out = tmp_path / "out"
    proc = _cli(str(study), "--out", str(out), "--workers", "2")
    _wait_for_tasks(proc, out, 2)
    os.killpg(proc.pid, signum)  # Ctrl-C signals the whole foreground group
    stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 130, stderr
    assert stderr.count("interrupted") == 1 and "Traceback" not in stderr, stderr
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "interrupted"
    n = len(_task_files(out))
    assert manifest["done"] == n < len(reference)
    _check_task_files(out)
    partial = _results(out)  # consolidated on the way out
    assert len(partial) == n and list(partial["task_index"]) == sorted(partial["task_index"])
    assert _run(str(study), "--out", str(out), "--workers", "2") == 0
    _same_numbers(reference, _results(out))


# --------------------------------------------------------------------------
# Dask distributed
# --------------------------------------------------------------------------
@pytest.mark.procs
def test_dask_local_cluster_gives_the_local_results(tiny_study, tiny_reference, tmp_path):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "dask"
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        code = _run(
            str(tiny_study),
            "--out",
            str(out),
            "--engine",
            "native",
            "--scheduler",
            cluster.scheduler_address,
        )
    assert code == 0
    _same_numbers(tiny_reference, _results(out))
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["runs"][-1]["scheduler"] == cluster.scheduler_address
    # (the fmu engine, the default with --scheduler too: tests/test_cluster_lanes.py)
    assert manifest["engine"] == "native"


def test_unreachable_scheduler(tiny_study, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(orchestration, "DASK_CONNECT_TIMEOUT_S", 1.0)
    out = tmp_path / "nodask"
    assert _run(str(tiny_study), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9") == 2
    assert "cannot connect to the Dask scheduler" in capsys.readouterr().err


# --------------------------------------------------------------------------
# Engines
# --------------------------------------------------------------------------
@pytest.mark.fmu
def test_fmu_engine_gives_the_native_numbers(tmp_path):
    pytest.importorskip("rths.fmi.engine")
    from rths.motions import G, load_motion

    # The first 8 s of farfield/2/a (its peak is at 4.7 s) as a record file: the
    # same study -> worker -> FMU engine -> results path as the whole 20 s record,
    # at 40 % of the FMU co-simulation time.
    m = load_motion("farfield/2/a")
    n = int(8.0 / m.dt) + 1
    record = tmp_path / "farfield-2-a-8s.txt"
    record.write_text(
        "".join(
            f"{t:.6f} {a / G:.9g}\n" for t, a in zip(m.time[:n], m.acceleration[:n], strict=True)
        )
    )
    study = _write(
        tmp_path,
        f"""
        motions = ["{record}"]
        frequencies = [1.0]
        presets = ["stiffness-moderate"]
        strength_ratios = [4.0]
        max_delay = "20ms"
        probe_delays = ["5ms"]
        """,
    )
    runs = {}
    for engine in ("native", "fmu"):
        out = tmp_path / engine
        assert _run(str(study), "--out", str(out), "--engine", engine, "--workers", "1") == 0
        runs[engine] = _results(out)
    a, b = runs["native"], runs["fmu"]
    assert list(b["engine"]) == ["fmu"]
    # a critical delay inside the bracket and a yielding specimen: the search ran
    assert not a["censored"][0] and a["ductility"][0] > 1
    for col in ("critical_delay_s", "ductility", "ductility_at_critical", "max_error_pct_at_5ms"):
        assert b[col][0] == pytest.approx(a[col][0], rel=1e-9), col


# --------------------------------------------------------------------------
# Bouc-Wen overrides and the mass
# --------------------------------------------------------------------------
@pytest.mark.fmu
def test_params_and_mass_reach_the_specimen_and_the_structure(tmp_path):
    from rths.motions import load_motion
    from rths.simulation.criticaldelay import find_critical_delays
    from rths.simulation.run import Specimen, Structure, prepare

    base = """
        motions = ["farfield/2/a"]
        frequencies = [1.0]
        presets = ["none"]
        strength_ratios = [4.0]
        targets = [5.0, 10.0]
        max_delay = "20ms"
        """
    study = _write(tmp_path, base + "params = {alpha = 0.5}\nmass = 2.0\n")
    out = tmp_path / "out"
    assert _run(str(study), "--out", str(out), "--workers", "1") == 0
    df = _results(out)
    assert list(df["params"]) == ['{"alpha": 0.5}'] * 2 and list(df["mass"]) == [2.0, 2.0]
    # the same configuration computed directly, without the study machinery
    dt = load_study(study).dt
    ag = load_motion("farfield/2/a").resampled(dt).acceleration
    prepared = prepare(
        ag,
        dt,
        Structure(1.0, 0.02, mass=2.0),
        Specimen("none", overrides={"alpha": 0.5}, strength_ratio=4.0),
    )
    direct, _ = find_critical_delays(
        prepared, load_study(study).actuators[0].actuator(), (5.0, 10.0), 0.02
    )
    assert list(df["critical_delay_s"]) == [r.critical_delay_s for r in direct]
    assert list(df["ductility"]) == [r.ductility for r in direct]
    # and the overrides changed the answer: without them it is another critical delay
    plain = _write(tmp_path, base, "plain.toml")
    assert _run(str(plain), "--out", str(tmp_path / "plain"), "--workers", "1") == 0
    ref = _results(tmp_path / "plain")
    assert list(ref["params"]) == ["{}", "{}"] and list(ref["mass"]) == [1.0, 1.0]
    assert (ref["critical_delay_s"] != df["critical_delay_s"]).all()
    assert set(ref["task_id"]).isdisjoint(df["task_id"])


# --------------------------------------------------------------------------
# FMU preflight: an engine that cannot run is one error, before any task
# --------------------------------------------------------------------------
def _assert_nothing_run(out: Path) -> None:
    assert _task_files(out) == []
    assert not (out / "manifest.json").exists() and not (out / "results.parquet").exists()


def test_fmus_that_cannot_be_built_stop_the_study_before_any_task(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "not-a-directory"
    blocker.write_text("")
    # a cache under a regular file cannot be created, even by root
    monkeypatch.setenv("RTHS_FMU_CACHE", str(blocker / "fmus"))
    study = _write(tmp_path, TINY)
    out = tmp_path / "out"
    assert _run(str(study), "--out", str(out), "--engine", "fmu", "--workers", "2") == 2
    err = capsys.readouterr().err
    assert "rths study: error: the fmu engine cannot run: building the FMUs failed" in err
    assert str(blocker / "fmus") in err and "--engine native" in err
    _assert_nothing_run(out)


@pytest.mark.fmu
def test_fmus_that_cannot_be_loaded_stop_the_study_before_any_task(tmp_path, capsys, monkeypatch):
    pytest.importorskip("rths.fmi.engine")
    from rths.fmi import build as fmus

    broken = {}
    for model in fmus.SUBSTRUCTURES:
        broken[model] = tmp_path / "broken" / f"{model}.fmu"
        broken[model].parent.mkdir(exist_ok=True)
        broken[model].write_bytes(b"not a zip file")
    monkeypatch.setattr(fmus, "ensure_fmus", lambda: broken)
    study = _write(tmp_path, TINY)
    out = tmp_path / "out"
    assert _run(str(study), "--out", str(out), "--engine", "fmu", "--workers", "1") == 2
    err = capsys.readouterr().err
    assert f"the FMUs in {tmp_path / 'broken'} do not load or run" in err
    _assert_nothing_run(out)
    # the native engine needs no preflight and the directory is still usable
    argv = ["--workers", "1", "--limit", "1", "--engine", "native"]
    assert _run(str(study), "--out", str(out), *argv) == 0
