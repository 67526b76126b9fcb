"""The lane FMUs' compiled fmi2DoStep (``fast_step_support``, called by the bridge).

A common step runs as a numba ``cfunc`` without Python; anything uncommon
(restarts, a step other than one fixed step, a time jump, a failure) declines
to the Python ``do_step``. Compared bit for bit with the native engine and with
the fast step switched off (``RTHS_FMI_FAST_STEP=0``, read when the bridge asks
a new Python instance), counting the Python ``do_step`` calls to show which
path ran; the bridge's handling of a status other than 0/1 with a probe slave.
"""

from __future__ import annotations

import ctypes
import importlib
import math
import os
import sys
from pathlib import Path

import pytest
from conftest import script_output, synthetic_motion
from test_bridge import build_pythonfmu
from test_lanes import DT, mixed_systems, native_runs, restart_systems, system

from rths.fmi import bridge
from rths.fmi.lanefmus import ensure_lane_fmus
from rths.physics import _kernel
from rths.physics.actuators import Actuator, history_length, pack
from rths.simulation.native import NativeEngine

MODELS = ("structure", "actuator", "specimen")

pytestmark = [
    pytest.mark.fmu,
    pytest.mark.cc,
    pytest.mark.skipif(_kernel.PURE_PYTHON, reason="the fast step needs numba"),
]


@pytest.fixture(scope="module")
def lane_cache(tmp_path_factory):
    """Lane FMUs (bridged) built into a temporary cache for this module."""
    cache = tmp_path_factory.mktemp("rths-fast-step-cache")
    old = os.environ.get("RTHS_FMU_CACHE")
    os.environ["RTHS_FMU_CACHE"] = str(cache)
    if bridge.compile_bridge(cache / "bridge") is None:
        pytest.skip(f"no FMI bridge: {bridge.unavailable_reason()}")
    yield cache
    if old is None:
        del os.environ["RTHS_FMU_CACHE"]
    else:
        os.environ["RTHS_FMU_CACHE"] = old


def _use(engine_system, monkeypatch, fast: bool) -> dict[str, int]:
    """Switch the fast step for the next runs of ``engine_system``'s instances and count
    their Python ``do_step`` calls per model."""
    monkeypatch.setenv("RTHS_FMI_FAST_STEP", "1" if fast else "0")
    for inst in engine_system.instances:
        inst.fresh = False  # reset at the next configure: the bridge asks again
    counts = dict.fromkeys(MODELS, 0)
    L = engine_system.lanes
    for model in MODELS:
        module = importlib.import_module(f"rths_lanes_{model}_l{L}_physics.fast_step_support")
        original = module.FastStep.__dict__["do_step"]

        def counted(self, t, h, _original=original, _model=model):
            counts[_model] += 1
            return _original(self, t, h)

        monkeypatch.setattr(module.FastStep, "do_step", counted)
    return counts


def _unstable_and_presets():
    systems = mixed_systems(5, seed=50)
    ag = synthetic_motion(duration=8.0, dt=DT, seed=5, pga_g=0.5)
    systems.append(system(ag, 150.0, "linear", Actuator(0.02)))  # overflows: the lane dies
    systems.append(system(ag[:2000], 4.0, "linear", Actuator(0.03)))  # past the limit
    limits = [1.0, math.inf, 0.3, 1.0, 2.0, math.inf, 0.05]
    return systems, limits


@pytest.mark.parametrize("lanes", [1, 5])
def test_fast_step_equals_native_and_the_python_path(lane_cache, monkeypatch, lanes):
    """Bouc-Wen presets, integrators, actuators, an overflowing and an unstable lane,
    more systems than lanes (restarts): the fast step, the Python path and the native
    engine give the same summaries bit for bit; with the fast step only the restart
    steps run Python."""
    from rths.fmi.lanemaster import LaneEngine

    systems, limits = _unstable_and_presets()
    exacts = [
        NativeEngine().run(s.with_actuator(Actuator()), record=True).history[0] for s in systems
    ]
    engine = LaneEngine(lanes)
    cosim = engine.system()
    want = native_runs(systems, limits, exacts)
    runs = {}
    for fast in (True, False):
        counts = _use(cosim, monkeypatch, fast)
        got = [r.summary for r in engine.run_many(systems, exacts, limits)]
        runs[fast] = got, dict(counts)  # (the next _use chains onto this counter)
    assert runs[True][0] == want
    assert runs[False][0] == want
    assert not want[5]["stable"] and not want[6]["stable"]
    longest = max(w["steps"] for w in want)
    for model in MODELS:
        # Python: at most one restart step per run (the lane's restart_<l> raised)
        assert runs[True][1][model] <= len(systems)
        assert runs[False][1][model] >= longest - 1  # every step (an ended run: one less)


def test_pool_restarts_and_growing_rings_fast_equal_python(lane_cache, monkeypatch):
    """Per-lane restarts through the pool (``run_jobs``), revived dead lanes, a
    restarted lane with a longer delay (a wider actuator ring, re-published to the
    fast step): fast step == Python path == native, bit for bit."""
    from rths.fmi.lanemaster import LaneEngine, LaneJob

    systems = restart_systems()
    limits = [1.0, 0.05, math.inf, 1.0, 0.5, math.inf, 0.3, 1.0, 1.0, 2.0, 1.0]
    engine = LaneEngine(3)
    cosim = engine.system()
    want = native_runs(systems, limits)
    widths = {}
    for fast in (True, False):
        counts = _use(cosim, monkeypatch, fast)
        out = {}
        queue = iter(range(len(systems)))

        def next_job(out=out, queue=queue):
            k = next(queue, None)
            if k is None:
                return None
            return LaneJob(systems[k], None, limits[k], lambda s, k=k: out.__setitem__(k, s))

        engine.run_jobs(next_job)
        assert [out[k] for k in range(len(systems))] == want
        python_steps = counts["actuator"]  # before the next _use chains onto it
        assert python_steps <= len(systems) if fast else python_steps > 1000
        widths[fast] = _ring_width(cosim)
    # the ring grew past its first width (the 0.045 s and 0.08 s delays) on both paths
    need = [history_length(pack(s.actuator, DT)) for s in systems]
    assert widths[True] == widths[False] == max(need) > max(need[:3])


def _ring_width(cosim) -> int:
    """The actuator ring length of the lane Actuator's live Python instance."""
    import gc

    gc.collect()  # the slaves' getter closures form cycles: drop the reset instances
    module = sys.modules[f"rths_lanes_actuator_l{cosim.lanes}_fmu"]
    # this cosim's instance (other modules' lane systems of this L stay cached)
    here = str(Path(cosim.actuator.fmu.unzipDirectory).resolve())
    (live,) = [
        o
        for o in gc.get_objects()
        if type(o) is module.Actuator and str(Path(o.resources).resolve()).startswith(here)
    ]
    return live._sent.shape[1]


def _messages(fast: bool, monkeypatch, steps):
    """Drive a Structure-L1 instance through ``steps`` ((t, h) pairs); per step the status
    and, on failure, the CosimError text; and the displacement after the last good step."""
    from rths.fmi.instance import FmuInstance

    monkeypatch.setenv("RTHS_FMI_FAST_STEP", "1" if fast else "0")
    inst = FmuInstance(ensure_lane_fmus(1)["Structure"], "s")
    inst.initialize({"step_size_0": DT, "natural_frequency_0": 2.0})
    vrs, _ = inst.refs("ground_acceleration_0", "restoring_force_0")
    inst.fmu.setReal(list(vrs), [1.5, 0.25])
    out = []
    for t, h in steps:
        status = inst.do_step(inst.component, t, h, 1)
        out.append((status, str(inst.fail("fmi2DoStep", status, t)) if status else None))
    x = inst.get("displacement_0")
    inst.free()
    return out, x


def test_uncommon_steps_decline_to_python_with_todays_messages(lane_cache, monkeypatch):
    """A step of two fixed steps (declined, then stepped twice by Python), a wrong step
    size, a time jump, and a step after a failure: the same statuses, results and
    messages whether the fast step is on or off."""
    ok = [(0.0, DT), (DT, DT), (2 * DT, 2 * DT), (4 * DT, DT)]
    on, x_on = _messages(True, monkeypatch, ok)
    off, x_off = _messages(False, monkeypatch, ok)
    assert on == off == [(0, None)] * 4
    assert x_on == x_off and x_on[0] != 0.0

    bad = [(0.0, DT), (DT, 1.5 * DT), (DT, DT)]
    on, _ = _messages(True, monkeypatch, bad)
    off, _ = _messages(False, monkeypatch, bad)
    assert on == off
    assert on[1][0] == 4 and "not a whole multiple" in on[1][1]

    jump = [(0.0, DT), (5 * DT, DT), (6 * DT, DT)]
    on, _ = _messages(True, monkeypatch, jump)
    off, _ = _messages(False, monkeypatch, jump)
    assert on == off
    assert on[1][0] == 4 and "does not follow the previous one" in on[1][1]
    assert on[2][0] != 0 and "earlier failure" in on[2][1]


def test_fast_step_is_offered_only_when_compiled_and_wanted(lane_cache, monkeypatch):
    from rths.fmi.lanemaster import LaneEngine

    LaneEngine(2).system()
    module = sys.modules["rths_lanes_specimen_l2_fmu"]
    slave = module.Specimen(instance_name="p", resources="", logger=None, visible=False)
    monkeypatch.setenv("RTHS_FMI_FAST_STEP", "1")
    fn, ctx = slave.fmi_fast_step()
    assert fn == module.Specimen._fast_cfunc.address and ctx != 0
    # not ready before initialisation: a call declines, nothing changes
    step = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_int64, ctypes.c_double, ctypes.c_double)(fn)
    assert step(ctx, 0.0, DT) == 1
    monkeypatch.setenv("RTHS_FMI_FAST_STEP", "0")
    assert slave.fmi_fast_step() is None


def test_a_raising_lane_step_reports_status_2_and_fails_the_fmu(lane_cache):
    """An exception inside the compiled lane loop: status 2 (after the clock advanced,
    as on the Python path), and fmi_fast_step_failed fails the FMU with a message."""
    import numba

    from rths.fmi.lanemaster import LaneEngine

    LaneEngine(2).system()
    fss = sys.modules["rths_lanes_structure_l2_physics.fast_step_support"]

    @numba.njit
    def raising(ctx, store, lanes):
        if lanes > 0:
            raise ZeroDivisionError("lane")

    # the shape of a lane slave's _compile_fast_step, around the raising loop
    @numba.cfunc(fss.SIGNATURE, nopython=True)
    def step(address, t, h):
        ctx, store, taken = fss.begin(address, t, h)
        if not taken:
            return fss.DECLINE
        try:
            raising(ctx, store, ctx[fss.C_LANES])
        except Exception:  # noqa: BLE001
            return fss.RAISED
        return fss.DONE

    module = sys.modules["rths_lanes_structure_l2_fmu"]
    slave = module.Structure(instance_name="s", resources="", logger=None, visible=False)
    for name in ("step_size_0", "step_size_1"):
        slave._store[slave._lane0[name[:-2]] + int(name[-1])] = DT
    slave.setup_experiment(0.0)
    slave.exit_initialization_mode()
    _, ctx = slave.fmi_fast_step()
    call = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_int64, ctypes.c_double, ctypes.c_double)
    assert call(step.address)(ctx, 0.0, DT) == fss.RAISED
    assert slave._clock.expected == DT and slave._clock.steps == 1
    assert slave.fmi_fast_step_failed(2, 0.0, DT) is False
    assert "compiled lane step raised an exception" in slave._fmi_failed
    assert slave._fast_ctx[fss.C_READY] == 0  # declined from now on
    assert call(step.address)(ctx, DT, DT) == fss.DECLINE


_PURE = """
import math, sys
sys.path.insert(0, sys.argv[1])
import test_lanes as t
from rths.fmi.lanemaster import LaneEngine
systems = t.mixed_systems(3, seed=60)
lim = [1.0, math.inf, 0.3]
engine = LaneEngine(2)
got = [r.summary for r in engine.run_many(systems, limits=lim)]
import rths_lanes_structure_l2_fmu as s
slave = s.Structure(instance_name="x", resources="", logger=None, visible=False)
print(got == t.native_runs(systems, lim), slave.fmi_fast_step())
"""


def test_pure_python_lanes_have_no_fast_step_and_still_work(lane_cache, tmp_path):
    env = dict(os.environ, RTHS_PURE_PYTHON="1")
    last = script_output(tmp_path / "pure.py", _PURE, os.path.dirname(__file__), env=env)
    assert last == "True None"


def test_lanes_on_pythonfmus_binary_run_with_numba(lane_cache, tmp_path):
    """Lane FMUs with pythonfmu's own binary (what a machine without a C compiler gets):
    they instantiate (pythonfmu runs a slave script's source a second time, where a
    numba function cached on disk cannot be made) and equal the native engine."""
    env = dict(os.environ, RTHS_FMI_BRIDGE="0")
    env.pop("RTHS_PURE_PYTHON", None)
    last = script_output(tmp_path / "stock.py", _PURE, os.path.dirname(__file__), env=env)
    assert last.startswith("True (")  # the slaves offer a fast step; nothing asks for it


# ----------------------------------------------------------------------------- bridge
PROBE = """
import ctypes

from pythonfmu import Fmi2Causality, Fmi2Slave, Real

FAST = ctypes.CFUNCTYPE(ctypes.c_int32, ctypes.c_int64, ctypes.c_double, ctypes.c_double)
STATUS = [0]


@FAST
def _fast(ctx, t, h):
    ctypes.c_double.from_address(ctx).value += 1.0  # the fast steps taken
    return STATUS[0]


class FastProbe(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x, self.y = 0.0, 0.0
        self.ctx = (ctypes.c_double * 1)()
        self.register_variable(Real("x", causality=Fmi2Causality.input))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def fmi_fast_step(self):
        return ctypes.cast(_fast, ctypes.c_void_p).value, ctypes.addressof(self.ctx)

    def do_step(self, t, h):
        self.y += 1.0  # the Python steps taken
        return True
{extra}
"""

FAILED = """
    def fmi_fast_step_failed(self, status, t, h):
        self.log(f"fast step failed {status} {t} {h}")
        return False
"""

DRIVER = r"""
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
d = extract(sys.argv[1])
md = read_model_description(d)
logs = []
fmu = FMU2Slave(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="probe")
fmu.instantiate(loggingOn=True, callbacks=None)
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode(); fmu.exitInitializationMode()
module = sys.modules["rths_test_fast_probe"]
out = []
def step(t, status):
    module.STATUS[0] = status
    try:
        fmu.doStep(t, 0.5)
        r = 0
    except Exception as e:
        r = e.status
    inst = [o for o in __import__("gc").get_objects() if type(o) is module.FastProbe][-1]
    out.append([status, r, inst.ctx[0], inst.y])
for t, s in enumerate([0, 0, 1, 7, 0, 1]):
    step(float(t), s)
print(json.dumps(out))
"""


@pytest.mark.parametrize("handler", [True, False])
def test_bridge_trusts_only_statuses_0_and_1(tmp_path, handler):
    """0: done without Python; 1: do_step runs; anything else: the fast step is dropped
    for the instance, and fmi_fast_step_failed reports it (fmi2Discard) or, without it,
    fmi2Error and every later step refused."""
    library = bridge.compile_bridge(tmp_path / "lib")
    source = PROBE.format(extra=FAILED if handler else "")
    stock = build_pythonfmu(tmp_path / "rths_test_fast_probe.py", source, "FastProbe")
    fmu = bridge.with_bridge(stock, tmp_path / "b" / "FastProbe.fmu", library)
    import json

    got = json.loads(script_output(tmp_path / "driver.py", DRIVER, str(fmu), timeout=120))
    # [status the function returns, fmi2DoStep's status, fast calls, Python do_step calls]
    head = [
        [0, 0, 1.0, 0.0],
        [0, 0, 2.0, 0.0],
        [1, 0, 3.0, 1.0],
        [7, 2 if handler else 3, 4.0, 1.0],
    ]
    assert got[:4] == head
    if handler:  # dropped: Python steps from now on
        assert got[4:] == [[0, 0, 4.0, 2.0], [1, 0, 4.0, 3.0]]
    else:  # refused until a reset
        assert got[4:] == [[0, 3, 4.0, 1.0], [1, 3, 4.0, 1.0]]
