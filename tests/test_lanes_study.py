"""Studies through the lane pool: ``engine = "fmu"`` with ``lanes = L``.

The rows equal the native engine's (every number, bit for bit), task by task,
the servo-hydraulic plant's too; memory stays flat as the batch grows.
"""

from __future__ import annotations

import textwrap
import tracemalloc
from pathlib import Path

import pandas as pd
import pytest

from rths.batch import lanepool as batch_lanes
from rths.batch.study import load_study
from rths.cli import main
from rths.errors import RthsInputError

pytestmark = [pytest.mark.fmu, pytest.mark.procs]  # test tiers: tests/conftest.py

# columns that differ between engines or runs of the same study
_VOLATILE = ["elapsed_s", "engine"]


def _record(tmp_path: Path, seconds: float, name: str, record: str = "farfield/2/a") -> Path:
    """The first ``seconds`` of a far-field record as a record file."""
    from rths.motions import G, load_motion

    m = load_motion(record)
    n = int(seconds / m.dt) + 1
    path = tmp_path / f"{name}.txt"
    path.write_text(
        "".join(
            f"{t:.6f} {a / G:.9g}\n" for t, a in zip(m.time[:n], m.acceleration[:n], strict=True)
        )
    )
    return path


def _study(tmp_path: Path, body: str, name: str = "study.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(body), encoding="utf-8")
    return p


def _rows(out: Path) -> pd.DataFrame:
    df = pd.read_parquet(out / "results.parquet")
    return df.drop(columns=_VOLATILE).sort_values(["task_index", "target_pct"])


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    d = tmp_path_factory.mktemp("lane-study")
    a = _record(d, 6.0, "a", "farfield/2/a")
    b = _record(d, 4.0, "b", "farfield/3/b")
    return _study(
        d,
        f"""
        motions = ["{a}", "{b}"]
        frequencies = [1.0, 2.0]
        presets = ["none", "stiffness-moderate"]
        strength_ratios = [4.0]
        targets = [5.0, 10.0]
        max_delay = "20ms"
        probe_delays = ["5ms", "8ms"]
        [[actuators]]
        model = "pure-delay"
        [[actuators]]
        model = "first-order-lag"
        compensation = "polynomial-2"
        """,
    )


def test_a_study_through_lanes_gives_the_native_rows(small_study, tmp_path):
    """16 tasks through 3 lanes (every lane restarts many times): every row equal."""
    out = {}
    for engine, extra in (("native", ["--workers", "1"]), ("fmu", ["--lanes", "3"])):
        out[engine] = tmp_path / engine
        argv = ["study", str(small_study), "--out", str(out[engine]), "--engine", engine]
        assert main([*argv, *extra, "--no-progress"]) == 0
    a, b = _rows(out["native"]), _rows(out["fmu"])
    assert len(a) == 32 and (a["status"] == "ok").all()
    # searches that ran and bracketed (not all censored)
    assert (~a["censored"]).sum() > 8
    pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True))
    manifest = (out["fmu"] / "manifest.json").read_text()
    assert '"lanes": 3' in manifest


def test_servo_hydraulic_tasks_through_lanes_give_the_native_rows(tmp_path):
    """The plant in the lane pool (loaded by each lane's specimen force) beside pure
    delays: every row equal to the native engine's (J1, probes, searches)."""
    a = _record(tmp_path, 3.0, "a", "farfield/2/a")
    b = _record(tmp_path, 2.0, "b", "farfield/3/b")
    study = _study(
        tmp_path,
        f"""
        motions = ["{a}", "{b}"]
        frequencies = [1.0, 2.0]
        presets = ["none"]
        strength_ratios = [4.0]
        targets = [5.0, 10.0]
        max_delay = "20ms"
        probe_delays = ["0ms", "5ms"]
        [[actuators]]
        model = "servo-hydraulic"
        [[actuators]]
        model = "pure-delay"
        """,
    )
    tasks = load_study(study).tasks()
    assert all(batch_lanes.lane_capable(t) for t in tasks)
    assert sum(t.actuator.model == "servo-hydraulic" for t in tasks) == 4
    out = {}
    for engine, extra in (("native", ["--workers", "1"]), ("fmu", ["--lanes", "3"])):
        out[engine] = tmp_path / engine
        argv = ["study", str(study), "--out", str(out[engine]), "--engine", engine]
        assert main([*argv, *extra, "--no-progress"]) == 0
    want, got = _rows(out["native"]), _rows(out["fmu"])
    assert len(want) == 16 and (want["status"] == "ok").all()
    assert want["j1_delay_s"].notna().sum() == 8  # the servo-hydraulic rows measured J1
    pd.testing.assert_frame_equal(want.reset_index(drop=True), got.reset_index(drop=True))


@pytest.mark.parametrize(
    "body, message",
    [
        (
            'lanes = 0\nengine = "fmu"\n',
            r"lanes: must be a whole number >= 1, got an integer \(0\)",
        ),
        ('lanes = 2.5\nengine = "fmu"\n', r"lanes: must be a whole number >= 1"),
        ('lanes = true\nengine = "fmu"\n', r"lanes: must be a whole number >= 1"),
        ("lanes = 8\n", r'lanes: lanes run the FMU engine: engine = "fmu"'),
    ],
)
def test_bad_lanes_in_a_study_file(tmp_path, body, message):
    p = _study(
        tmp_path,
        'motions = ["farfield/2/a"]\nfrequencies = [1.0]\npresets = ["none"]\n'
        "strength_ratios = [4.0]\n" + body,
    )
    with pytest.raises(RthsInputError, match=message):
        load_study(p)


def test_lanes_resolution():
    assert batch_lanes.resolve_lanes(None, None, "fmu") == batch_lanes.DEFAULT_FMU_LANES
    assert batch_lanes.resolve_lanes(8, None, "fmu") == 8
    assert batch_lanes.resolve_lanes(8, 1, "fmu") == 1
    assert batch_lanes.resolve_lanes(None, None, "native") == 1
    with pytest.raises(RthsInputError, match="--lanes 4: lanes run the FMU engine"):
        batch_lanes.resolve_lanes(None, 4, "native")
    with pytest.raises(RthsInputError, match="--lanes must be a whole number >= 1"):
        batch_lanes.resolve_lanes(None, 0, "fmu")


def test_cli_lanes_with_the_native_engine_is_one_line_error(small_study, tmp_path, capsys):
    argv = ["study", str(small_study), "--out", str(tmp_path / "x"), "--engine", "native"]
    assert main([*argv, "--lanes", "8", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--lanes 8: lanes run the FMU engine" in err and "Traceback" not in err


def _peak_memory(tasks) -> int:
    """Peak traced memory [bytes] while the lane pool runs ``tasks`` (rows kept as counts)."""
    n = 0
    tracemalloc.start()
    try:
        for _, rows in batch_lanes.run_tasks_lanes(tasks, 4):
            n += len(rows)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.slow
def test_memory_stays_flat_as_the_batch_grows(tmp_path):
    """10 vs 100 tasks through 4 lanes: the peak stays about the same (tasks in
    flight keep summaries; at most L + 2 are in flight; a finished or dropped run
    keeps no system, motion or reference)."""
    rec = _record(tmp_path, 0.4, "short")
    freqs = ", ".join(str(1.0 + 0.05 * k) for k in range(50))
    study = _study(
        tmp_path,
        f"""
        engine = "fmu"
        motions = ["{rec}"]
        frequencies = [{freqs}]
        presets = ["none", "stiffness-moderate"]
        strength_ratios = [4.0]
        max_delay = "10ms"
        search_grid = ["2ms", "5ms"]
        """,
    )
    tasks = load_study(study).tasks()
    assert len(tasks) == 100
    # FMUs loaded and compiled, and the worker's bounded caches (motions, up to
    # rths.batch.tasks.MOTION_CACHE_SIZE) filled, before measuring: what is left to
    # grow is what the batch itself keeps
    _peak_memory(tasks)
    small, large = _peak_memory(tasks[:10]), _peak_memory(tasks)
    # measured 0.90 MB vs 0.98 MB: finished runs free their systems at once
    assert large < 1.5 * small, (small, large)
