"""Lane FMUs and the lane master: L systems per FMU instance, equal to the native engine.

Also the ask/tell critical-delay search (:class:`CriticalDelaySearch`), its
Brent port against scipy's brentq, and the lockstep driver over the lanes.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from dataclasses import replace
from functools import partial

import numpy as np
import pytest
from conftest import synthetic_motion
from scipy.optimize import brentq

from rths.cli import main as cli_main
from rths.errors import RthsInputError
from rths.fmi import build
from rths.fmi.engine import FmuEngine
from rths.fmi.lanefmus import build_lane_fmus, lane_fmu_name, require_lanes
from rths.fmi.lanemaster import LaneEngine
from rths.physics.actuators import Actuator
from rths.physics.boucwen import PRESETS
from rths.simulation.criticaldelay import (
    DEFAULT_GRID,
    UNSTABLE_ERROR_PCT,
    CriticalDelaySearch,
    brent_root,
    find_critical_delays,
    find_critical_delays_many,
)
from rths.simulation.native import NativeEngine
from rths.simulation.run import Specimen, Structure, prepare
from rths.simulation.system import ResolvedSpecimen, System

pytestmark = [pytest.mark.fmu]  # test tiers: tests/conftest.py

DT = 1.0 / 1024.0
INTEGRATORS = ("CR", "Newmark-explicit", "central-difference")
ACTUATORS = (
    Actuator(0.0),
    Actuator(0.006),
    Actuator(0.0037, "pure-delay", "polynomial-2"),
    Actuator(0.005, "pure-delay", "inverse"),
    Actuator(0.004, "first-order-lag"),
    Actuator(0.003, "first-order-lag", "polynomial-1", compensation_delay=0.002),
)


@pytest.fixture(scope="module")
def lane_cache(tmp_path_factory):
    """Lane FMUs built into a temporary cache for this module."""
    cache = tmp_path_factory.mktemp("rths-lane-cache")
    old = os.environ.get("RTHS_FMU_CACHE")
    os.environ["RTHS_FMU_CACHE"] = str(cache)
    yield cache
    if old is None:
        del os.environ["RTHS_FMU_CACHE"]
    else:
        os.environ["RTHS_FMU_CACHE"] = old


@pytest.fixture(params=["compiled", "python"])
def master_loop(request, monkeypatch):
    """The lane master's step loop: numba-compiled (calling the FMI functions by
    address) or the Python loop (ctypes calls); both must give the same bits."""
    from rths.fmi import lanemaster as lane_master

    compiled = request.param == "compiled"
    if compiled and not lane_master._compiled_default():
        pytest.skip("numba is not available")
    monkeypatch.setattr(lane_master.LaneCosim, "compiled", compiled)
    calls = []
    real = lane_master.LaneCosim._tables

    def spy(self, flag):
        tables = real(self, flag)
        calls.append(tables.compiled)
        return tables

    monkeypatch.setattr(lane_master.LaneCosim, "_tables", spy)
    yield request.param
    # the compiled step really ran (not the interpreted fallback), or the interpreted one
    assert calls and set(calls) == {compiled}


def system(ag, f, preset, actuator, integrator="CR", zeta=0.03, uy=0.01):
    omega = 2.0 * math.pi * f
    parameters = PRESETS.get(preset)
    specimen = ResolvedSpecimen(
        preset, parameters, omega**2, omega, None if preset == "linear" else uy, "model"
    )
    return System(Structure(f, zeta, 1.0), specimen, actuator, integrator, DT, ag)


def mixed_systems(count, seed=0):
    """Systems over presets, integrators, actuators and record lengths."""
    presets = list(PRESETS)
    out = []
    for j in range(count):
        ag = synthetic_motion(duration=0.6 + 0.15 * (j % 5), dt=DT, seed=seed + j, pga_g=0.6)
        out.append(
            system(
                ag,
                0.8 + 0.35 * (j % 4),
                presets[j % len(presets)],
                ACTUATORS[j % len(ACTUATORS)],
                INTEGRATORS[j % len(INTEGRATORS)],
            )
        )
    return out


def native_runs(systems, limits, exacts=None):
    engine = NativeEngine()
    exacts = exacts or [None] * len(systems)
    return [
        engine.run(s, x_exact=xe, limit=lim).summary
        for s, xe, lim in zip(systems, exacts, limits, strict=True)
    ]


# ----------------------------------------------------------------------------- FMUs
def test_lane_fmus_build_and_validate(lane_cache):
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    paths = build_lane_fmus(3)
    assert [p.name for p in paths.values()] == [
        lane_fmu_name(m, 3) for m in ("Structure", "Actuator", "Specimen")
    ]
    for path in paths.values():
        assert validate_fmu(str(path)) == []
    md = read_model_description(str(paths["Structure"]))
    refs = {v.name: v.valueReference for v in md.modelVariables}
    # one variable's lanes, and the two inputs, are consecutive value references
    block = [
        refs[f"{n}_{lane}"] for n in ("ground_acceleration", "restoring_force") for lane in range(3)
    ]
    assert block == list(range(block[0], block[0] + 6))
    assert {"displacement_2", "natural_frequency_0", "integrator_1"} <= refs.keys()
    assert "displacement" not in refs


def test_cli_build_lanes(lane_cache, capsys):
    assert cli_main(["fmus", "build", "--lanes", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert sorted(os.path.basename(p) for p in out["fmus"].values()) == [
        "Actuator-L2.fmu",
        "Specimen-L2.fmu",
        "Structure-L2.fmu",
    ]
    assert cli_main(["fmus", "build", "--lanes", "0"]) == 2
    assert "--lanes must be a whole number >= 1, got 0" in capsys.readouterr().err
    # L = 1 is today's single-system set
    assert cli_main(["fmus", "build", "--lanes", "1", "--json"]) == 0
    single = json.loads(capsys.readouterr().out)["fmus"]
    assert {m: single[m] for m in ("Structure", "Actuator", "Specimen")} == {
        m: str(p) for m, p in build.build_fmus().items()
    }


@pytest.mark.parametrize("bad", [0, -1, 2.5, "x", None])
def test_lanes_must_be_whole(bad):
    with pytest.raises(RthsInputError, match="number of lanes"):
        require_lanes(bad)


def test_vectorised_accessors_keep_the_rules(lane_cache):
    """The slow path: a permuted read, a fixed parameter after initialisation, setting an output.

    ``step_size_<l>`` is fixed; the other parameters are tunable (applied at the
    lane's next restart).
    """
    from rths.fmi.instance import FmuInstance

    paths = build_lane_fmus(2)
    inst = FmuInstance(paths["Actuator"], "actuator")
    inst.initialize({"delay_0": 0.002, "delay_1": 0.004})
    fmu = inst.fmu
    v = {name: var.valueReference for name, var in inst.variables.items()}
    assert fmu.getReal([v["delay_1"], v["delay_0"]]) == [0.004, 0.002]
    fmu.setReal([v["command_1"], v["command_0"]], [2.0, 1.0])
    assert fmu.getReal([v["command_0"], v["command_1"]]) == [1.0, 2.0]
    with pytest.raises(Exception):  # noqa: B017 - fmpy raises its own exception type
        fmu.setReal([v["step_size_0"]], [0.1])
    fmu.setReal([v["delay_0"]], [0.1])  # tunable
    assert fmu.getReal([v["delay_0"]]) == [0.1]
    inst.failed = inst.corrupt = True  # pythonfmu reported fmi2Fatal: abandon it
    inst.free()
    inst = FmuInstance(paths["Actuator"], "actuator2")
    inst.initialize({})
    v = {name: var.valueReference for name, var in inst.variables.items()}
    with pytest.raises(Exception):  # noqa: B017
        inst.fmu.setReal([v["measured_displacement_0"]], [0.1])
    inst.failed = inst.corrupt = True
    inst.free()


def test_different_steps_are_refused(lane_cache):
    a = mixed_systems(2)
    b = [a[0], replace(a[1], dt=DT / 2)]
    with pytest.raises(RthsInputError, match="one time step"):
        LaneEngine(2).run_many(b)


def test_servo_hydraulic_lanes_restart_among_others_as_native(lane_cache):
    """The plant loaded by each lane's own specimen force (``restoring_force_<l>``),
    lanes restarting from one model to the other: every summary the native one."""
    a = mixed_systems(5)
    servo = [Actuator(0.0, model="servo-hydraulic"), Actuator(0.002, model="servo-hydraulic",
                                                              b1=430.0)]  # fmt: skip
    systems = [a[0], replace(a[1], actuator=servo[0]), a[2], replace(a[3], actuator=servo[1]),
               replace(a[4], actuator=servo[0])]  # fmt: skip
    limits = [math.inf] * len(systems)
    exacts = [
        NativeEngine().run(s.with_actuator(Actuator()), record=True).history[0] for s in systems
    ]
    got = LaneEngine(2).run_many(systems, exacts, limits)
    assert [r.summary for r in got] == native_runs(systems, limits, exacts)


# ----------------------------------------------------------------------------- lanes == native
@pytest.mark.parametrize("lanes, block", [(1, 4096), (4, 4096), (4, 97)])
def test_lanes_equal_native_bit_for_bit(lane_cache, master_loop, monkeypatch, lanes, block):
    """Presets, integrators, actuator models, compensators, record lengths: each lane is
    the native engine's run exactly, whatever shares the FMU call with it (also when
    the motions are fed in short blocks)."""
    from rths.fmi import lanemaster as lane_master

    monkeypatch.setattr(lane_master._Blocks, "size", block)
    systems = mixed_systems(9)
    limits = [0.5, 1.0, math.inf, 0.5, 1.0, math.inf, 0.2, 1.0, 2.0]
    exacts = [
        NativeEngine().run(s.with_actuator(Actuator()), record=True).history[0] for s in systems
    ]
    got = LaneEngine(lanes).run_many(systems, exacts, limits)
    assert [r.summary for r in got] == native_runs(systems, limits, exacts)
    assert all(
        r.summary["max_abs_error"] > 0
        for r, s in zip(got, systems, strict=True)
        if s.actuator.delay > 0
    )


def test_unstable_lanes_are_frozen_at_their_own_step(lane_cache, master_loop):
    """Lanes going unstable at different steps (past the limit; overflowing to a
    non-finite force or acceleration with no limit) next to stable ones of other
    lengths: every lane's summary is frozen where the native engine stops."""
    ag = synthetic_motion(duration=8.0, dt=DT, seed=5, pga_g=0.5)
    systems = [
        system(ag, 2.0, "linear", Actuator(0.03)),  # past the stability limit
        system(ag[:900], 1.0, "stiffness-moderate", Actuator(0.002)),
        system(ag, 150.0, "linear", Actuator(0.02)),  # grows until it overflows
        system(ag[:7000], 150.0, "linear", Actuator(0.02), "Newmark-explicit"),
        system(ag[:1500], 1.5, "strength-significant", Actuator(0.01)),
    ]
    limits = [0.05, 1.0, math.inf, math.inf, 0.3]
    got = [r.summary for r in LaneEngine(5).run_many(systems, limits=limits)]
    want = native_runs(systems, limits)
    assert got == want
    assert [g["stable"] for g in got] == [False, True, False, False, True]
    assert len({g["steps"] for g in got}) == 5


def test_more_systems_than_lanes_run_in_chunks(lane_cache):
    systems = mixed_systems(7, seed=3)
    limits = [1.0] * 7
    got = LaneEngine(3).run_many(systems, limits=limits)
    assert [r.summary for r in got] == native_runs(systems, limits)


def _pool_jobs(systems, limits, exacts, order):
    """A lane pool's next_job over ``systems`` in ``order``; results by index."""
    from rths.fmi.lanemaster import LaneJob

    out = {}
    queue = iter(order)

    def next_job():
        k = next(queue, None)
        if k is None:
            return None
        return LaneJob(
            systems[k], exacts[k], limits[k], lambda summary, k=k: out.__setitem__(k, summary)
        )

    return next_job, out


def restart_systems():
    """Runs whose lanes restart with longer delays (a wider ring), after unstable runs
    (a dead lane revived) and with every kind of actuator, integrator and preset."""
    ag = synthetic_motion(duration=2.0, dt=DT, seed=11, pga_g=0.6)
    mixed = mixed_systems(6, seed=21)
    return [
        system(ag, 1.2, "stiffness-moderate", Actuator(0.001)),  # long, in flight throughout
        system(ag[:1000], 4.0, "linear", Actuator(0.03)),  # unstable past the limit
        # overflows to a non-finite force: the FMU lane dies, and is revived by a restart
        system(
            synthetic_motion(duration=8.0, dt=DT, seed=5, pga_g=0.5),
            150.0,
            "linear",
            Actuator(0.02),
        ),
        mixed[0],
        system(ag[:700], 1.0, "strength-significant", Actuator(0.045)),  # a longer ring
        mixed[1],
        system(ag[:400], 1.5, "linear", Actuator(0.08, "first-order-lag", "polynomial-2")),
        mixed[2],
        mixed[3],
        mixed[4],
        mixed[5],
    ]


@pytest.mark.parametrize("lanes, block", [(2, 4096), (3, 97)])
def test_lane_pool_restarts_equal_native_bit_for_bit(
    lane_cache, master_loop, monkeypatch, lanes, block
):
    """Per-lane restart: a lane whose run ended restarts at once with the next system
    (its own clock, state, ring and parameters) while the others go on; every run
    equals the native engine's, bit for bit."""
    from rths.fmi import lanemaster as lane_master

    monkeypatch.setattr(lane_master._Blocks, "size", block)
    systems = restart_systems()
    n = len(systems)
    limits = [1.0, 0.05, math.inf, 1.0, 0.5, math.inf, 0.3, 1.0, 1.0, 2.0, 1.0]
    exacts = [
        NativeEngine().run(s.with_actuator(Actuator()), record=True).history[0] for s in systems
    ]
    cosim = lane_master.get_lane_system(lanes)
    next_job, out = _pool_jobs(systems, limits, exacts, range(n))
    cosim.run_jobs(next_job)
    want = native_runs(systems, limits, exacts)
    assert [out[k] for k in range(n)] == want
    assert not want[1]["stable"] and not want[2]["stable"]
    # the lanes ran one after another: the pool restarted lanes n - lanes times
    assert sorted(out) == list(range(n))


def test_lane_pool_picks_up_work_queued_by_finished_runs(lane_cache):
    """A job's done() may queue the next run (an ask/tell search): idle lanes take it."""
    from rths.fmi.lanemaster import LaneJob, get_lane_system

    systems = mixed_systems(5, seed=30)
    pending = [0]  # one run queued at a time, the next one when it finishes
    out = {}

    def done(k, summary):
        out[k] = summary
        if k + 1 < len(systems):
            pending.append(k + 1)

    def next_job():
        if not pending:
            return None
        k = pending.pop()
        return LaneJob(systems[k], None, 1.0, lambda s, k=k: done(k, s))

    get_lane_system(4).run_jobs(next_job)
    assert [out[k] for k in range(5)] == native_runs(systems, [1.0] * 5)


def test_lanes_pure_python_inside_equal_native(lane_cache, tmp_path):
    """Without numba (RTHS_PURE_PYTHON=1) the lane loops are plain Python: same numbers."""
    script = tmp_path / "pure.py"
    script.write_text(
        "import sys, math\n"
        f"sys.path.insert(0, {os.path.dirname(__file__)!r})\n"
        "import test_lanes as t\n"
        "from rths.fmi.lanemaster import LaneEngine\n"
        "systems = t.mixed_systems(5, seed=8)\n"
        "lim = [1.0, math.inf, 0.3, 1.0, 1.0]\n"
        "got = [r.summary for r in LaneEngine(5).run_many(systems, limits=lim)]\n"
        "print('same' if got == t.native_runs(systems, lim) else 'different')\n"
        "# per-lane restarts in plain Python: 11 runs through 3 lanes\n"
        "systems = t.restart_systems()\n"
        "lim = [1.0, 0.05, math.inf, 1.0, 0.5, math.inf, 0.3, 1.0, 1.0, 2.0, 1.0]\n"
        "got = [r.summary for r in LaneEngine(3).run_many(systems, limits=lim)]\n"
        "print('same' if got == t.native_runs(systems, lim) else 'different')\n"
    )
    env = dict(os.environ, RTHS_PURE_PYTHON="1")
    done = subprocess.run(
        [sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().splitlines()[-2:] == ["same", "same"]


# ----------------------------------------------------------------------------- Brent
def _functions():
    rng = np.random.default_rng(3)
    fs = [
        (lambda x: x**3 - 2 * x - 5, 2.0, 3.0),
        (lambda x: math.exp(x) - 10.0, 0.0, 5.0),
        (lambda x: math.cos(x) - x, 0.0, 1.0),
        (lambda x: (x - 0.3) ** 9, 0.0, 1.0),  # flat root: many bisections
        (lambda x: 1.0 if x > 0.0123 else -1.0, 0.0, 0.05),  # a step (an unstable run)
        (lambda x: math.atan(1e4 * (x - 0.7)), 0.0, 1.0),
        (lambda x: x - 0.25, 0.25, 1.0),  # a root at the bracket's end
    ]
    for _ in range(40):
        c = rng.uniform(0.001, 0.05)
        p = rng.uniform(0.5, 4.0)
        fs.append((lambda x, c=c, p=p: (x / c) ** p * 10.0 - 10.0, 0.0005 * rng.uniform(0, 1), 0.1))
    return fs


def _drive(gen, f):
    calls = []
    x = next(gen)
    try:
        while True:
            calls.append(x)
            x = gen.send(f(x))
    except StopIteration as stop:
        return stop.value, calls


@pytest.mark.parametrize("xtol, rtol", [(1e-7, 0.005 / 4), (1e-12, 1e-10), (2e-12, 1e-14)])
def test_brent_root_is_scipy_brentq(xtol, rtol):
    """Same iterates, same root, to the last bit."""
    for f, a, b in _functions():
        calls = []
        try:
            want = brentq(
                lambda x, f=f, calls=calls: calls.append(x) or f(x),
                a,
                b,
                xtol=xtol,
                rtol=rtol,
                maxiter=100,
            )
        except RuntimeError:  # no convergence: the port must fail alike, same iterates
            mine = []
            with pytest.raises(RuntimeError, match="converge"):
                _drive(
                    brent_root(a, b, xtol, rtol, 100), lambda x, f=f, m=mine: m.append(x) or f(x)
                )
            assert mine == calls
            continue
        got, got_calls = _drive(brent_root(a, b, xtol, rtol, 100), f)
        assert got == want
        assert got_calls == calls


def test_brent_root_errors_as_scipy():
    gen = brent_root(0.0, 1.0, 1e-7, 1e-3, 60)
    next(gen)
    gen.send(1.0)
    with pytest.raises(ValueError, match="different signs"):
        gen.send(2.0)
    gen = brent_root(0.0, 1.0, 1e-300, 1e-15, 2)
    with pytest.raises(RuntimeError, match="converge"):
        _drive(gen, lambda x: (x - 0.3) ** 9)
    with pytest.raises(ValueError, match="xtol"):
        next(brent_root(0.0, 1.0, 0.0, 1e-3, 60))


# ----------------------------------------------------------------------------- searches
def _reference_search(prepared, actuator, targets, max_delay=0.05, rtol=0.005):
    """The critical-delay search written with scipy's brentq (the algorithm as it was)."""
    cache = {}

    def summary(d):
        if d not in cache:
            cache[d], _ = prepared.run(replace(actuator, delay=d))
        return cache[d]

    def error(d):
        if d == 0.0:
            return 0.0
        s = summary(d)
        return (
            s.max_error_pct if s.stable and math.isfinite(s.max_error_pct) else UNSTABLE_ERROR_PCT
        )

    points = sorted({g for g in DEFAULT_GRID if 0.0 < g < max_delay} | {max_delay})
    brackets, lower, pending = {}, 0.0, sorted(set(targets))
    for g in points:
        if not pending:
            break
        err = error(g)
        while pending and err > pending[0]:
            brackets[pending.pop(0)] = (lower, g)
        lower = g
    found = {t: (max_delay, True) for t in pending}
    for t, (lo, hi) in brackets.items():
        root = brentq(
            lambda d, t=t: error(d) - t,
            lo,
            hi,
            xtol=rtol * lo if lo > 0 else 1e-7,
            rtol=rtol / 4,
            maxiter=60,
        )
        found[t] = (root, False)
    return {t: found[t] for t in targets}, len(cache)


@pytest.fixture(scope="module")
def prepared_runs():
    out = []
    for j, (f, preset) in enumerate(
        [(1.0, "stiffness-moderate"), (2.0, "linear"), (1.5, "strength-slight"), (0.8, "none")]
    ):
        ag = synthetic_motion(duration=3.0 + j, dt=DT, seed=20 + j, pga_g=0.4)
        specimen = Specimen(preset, strength_ratio=None if preset == "linear" else 3.0)
        out.append(prepare(ag, DT, Structure(f, 0.05, 1.0), specimen))
    return out


def test_find_critical_delays_unchanged(prepared_runs):
    """The ask/tell search gives the critical delays of the scipy-brentq search bit for bit."""
    targets = [5.0, 10.0, 40.0]
    for prepared in prepared_runs:
        for actuator in (Actuator(), Actuator(model="first-order-lag", compensation="inverse")):
            results, probes = find_critical_delays(prepared, actuator, targets)
            want, n_runs = _reference_search(prepared, actuator, targets)
            assert [(r.critical_delay_s, r.censored) for r in results] == [want[t] for t in targets]
            assert results[0].n_runs == n_runs == len(probes)


def test_ask_tell_protocol(prepared_runs):
    search = CriticalDelaySearch(prepared_runs[0], Actuator(), [10.0])
    asked = []
    while (d := search.ask()) is not None:
        asked.append(d)
        summary, _ = prepared_runs[0].run(search.actuator_at(d))
        search.tell(summary)
    assert search.done
    assert len(asked) == len(set(asked))  # each delay run once
    assert asked[:3] == list(DEFAULT_GRID[:3])
    (result,), probes = search.result()
    assert [d for d, _ in probes] == sorted(asked)
    with pytest.raises(RthsInputError, match="asked for no run"):
        search.tell(summary)
    with pytest.raises(RthsInputError, match="not finished"):
        CriticalDelaySearch(prepared_runs[0], Actuator()).result()


@pytest.mark.parametrize("lanes", [2, 3])
def test_pooled_searches_equal_sequential(lane_cache, prepared_runs, lanes):
    """Searches through a lane pool (fewer lanes than searches, each lane restarting
    with whichever search needs a run) = the searches one by one, bit for bit."""
    actuators = [
        Actuator(),
        Actuator(compensation="polynomial-2"),
        Actuator(),
        Actuator(model="first-order-lag"),
    ]
    targets = [10.0, 30.0]
    pairs = list(zip(prepared_runs, actuators, strict=True))
    sequential = [find_critical_delays(p, a, targets) for p, a in pairs]
    searches = (CriticalDelaySearch(p, a, targets) for p, a in pairs)  # taken lazily
    assert find_critical_delays_many(searches, FmuEngine(), lanes) == sequential


@pytest.mark.parametrize("block", [4096, 97])
def test_lane_pool_records_x_and_x_m(lane_cache, master_loop, monkeypatch, block):
    """A job with ``record`` hands back x and x_m of steps 0 … n-1: the native history[:2],
    bit for bit, also when its lane restarted in the middle of a block, next to jobs
    without."""
    from rths.fmi import lanemaster as lane_master

    monkeypatch.setattr(lane_master._Blocks, "size", block)
    # recorded: an exact run, the servo-hydraulic plant and a delay (x_m not x)
    actuators = [Actuator(), Actuator(), Actuator(0.0, "servo-hydraulic"), Actuator(),
                 Actuator(0.003)]  # fmt: skip
    systems = [
        s.with_actuator(a) for s, a in zip(mixed_systems(5, seed=40), actuators, strict=True)
    ]
    out = {}
    jobs = iter(range(5))

    def next_job():
        k = next(jobs, None)
        if k is None:
            return None
        if k % 2:
            return lane_master.LaneJob(systems[k], None, 1e3, partial(out.__setitem__, k))
        done = lambda summary, x, k=k: out.__setitem__(k, (summary, x))  # noqa: E731
        return lane_master.LaneJob(systems[k], None, 1e3, done, record=True)

    lane_master.get_lane_system(2).run_jobs(next_job)
    for k in range(5):
        want = NativeEngine().run(systems[k], record=k % 2 == 0, limit=1e3)
        if k % 2:
            assert out[k] == want.summary
            continue
        summary, history = out[k]
        assert summary == want.summary
        assert np.array_equal(history, want.history[:2])  # x, x_m


def test_a_failing_fmi_call_is_reported_alike_by_both_loops(lane_cache, monkeypatch):
    """An FMU refusing a step (here a communication step that is not its fixed step)
    stops either loop with the same CosimError: FMU, function, time."""
    from rths.fmi import lanemaster as lane_master
    from rths.fmi.instance import CosimError

    systems = mixed_systems(2, seed=7)
    messages = []
    for compiled in (True, False):
        monkeypatch.setattr(lane_master.LaneCosim, "compiled", compiled)
        cosim = lane_master.get_lane_system(2)
        cosim.configure(systems)
        cosim.dt = cosim.dt * 1.5  # the master now sends steps the FMUs refuse
        with pytest.raises(CosimError) as err:
            cosim.run([s.ground_acceleration for s in systems], limits=[1.0, 1.0])
        messages.append(str(err.value))
        cosim.dt = None
    assert messages[0] == messages[1]
    assert messages[0].startswith("Structure 'structure' at t = 0 s: communication step")
