"""The FMI bridge: microseconds per run-step, pythonfmu's binary against the bridge.

Run::

    python benchmarks/bench_bridge.py [--duration 10] [--lanes 1,8,64] [--reps 3]

Not a test: it asserts nothing about speed, it prints tables.

What is timed
-------------
*lane FMUs*: ``LaneEngine(L).run_many`` of L Bouc-Wen systems (the systems
of ``bench_lanes.py``), per lane and per step, through

- *stock*: the lane FMUs as built (:func:`rths.fmi.lanefmus.ensure_lane_fmus`,
  pythonfmu's binary);
- *lists*: the bridge, with the lane slaves as they are (the list protocol);
- *views*: the bridge with ``lane_buffers=True`` but the direct store
  disabled: the memoryview methods ``set_real_buffer``/``get_real_buffer``;
- *direct*: the bridge with ``lane_buffers=True``: ``fmi_real_store``, a
  ``memcpy`` in C for every set and get of the loop.

The lane slaves also offer the compiled doStep now, which the bridged
variants take (run with ``RTHS_FMI_FAST_STEP=0`` for the figures without it).

The native engine runs the same systems in the same process
(``NativeEngine.run``), so each ratio is measured in one run. Every variant
runs in its own process: lane FMUs of one L share their Python modules within
a process. The first run (extraction, numba JIT) is made and
discarded; the figure is the best of ``--reps``.

*fast step*: the lane FMUs as built (bridged, direct store) with the compiled
fmi2DoStep of ``fast_step_support`` on and off (``RTHS_FMI_FAST_STEP=0``),
per lane and per run-step, and ``fmi2DoStep`` alone per FMU (called from
numba-compiled code, L lanes at rest, inputs held), with the native engine
in the same process (``--fast-only`` prints just this part).

*single FMUs*: ``FmuEngine`` (the compiled master of :mod:`rths.fmi.compiled`
when numba is importable) over Structure/Actuator/Specimen.fmu, stock and
bridged (the list protocol: these slaves have no buffer methods), per step.

The machine's load (``os.getloadavg``) is printed with the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_lanes import best, systems  # noqa: E402


def bridged_set(paths: dict, lane_buffers: bool) -> dict:
    from rths.fmi import bridge
    from rths.fmi.build import cache_root

    library = bridge.compile_bridge(cache_root() / "bridge")
    if library is None:
        raise SystemExit(f"bench_bridge: {bridge.unavailable_reason()}")
    out = cache_root() / "bridge" / f"fmus-{bridge.bridge_hash()}"
    return {
        m: bridge.with_bridge(p, out / Path(p).parent.name / Path(p).name, library, lane_buffers)
        for m, p in paths.items()
    }


def call_costs(cosim, lanes: int, reps: int) -> dict | None:
    """us per fmi2SetReal of the Structure's 2L inputs and per fmi2GetReal of its L
    displacements, called from numba-compiled code (no ctypes); None without numba."""
    import ctypes

    from rths.fmi import compiled

    if not compiled.AVAILABLE:
        return None
    import numba

    real = compiled._fmi2_real

    @numba.njit
    def calls(fn, component, vrs, nvr, values, k):
        status = 0
        for _ in range(k):
            status |= real(fn, component, vrs, nvr, values)
        return status

    s = cosim.structure
    names = [
        f"{n}_{lane}" for n in ("ground_acceleration", "restoring_force") for lane in range(lanes)
    ]
    out = {}
    for label, function, refs in (
        ("set", s.set_real, s.refs(*names)),
        ("get", s.get_real, s.refs(*[f"displacement_{lane}" for lane in range(lanes)])),
    ):
        vrs, nvr = refs
        values = (ctypes.c_double * nvr.value)()
        args = (
            ctypes.cast(function, ctypes.c_void_p).value,
            s.component.value,
            ctypes.addressof(vrs),
            nvr.value,
            ctypes.addressof(values),
        )
        assert calls(*args, 1) == 0
        k = 20000
        out[label] = 1e6 * best(lambda a=args, k=k: calls(*a, k), reps) / k
    return out


def do_step_costs(cosim, reps: int) -> dict | None:
    """us per fmi2DoStep of each lane FMU (one fixed step, inputs held), called from
    numba-compiled code; None without numba."""
    from rths.fmi import compiled

    if not compiled.AVAILABLE:
        return None
    import ctypes

    import numba

    step = compiled._fmi2_do_step

    @numba.njit
    def steps(fn, component, t0, h, k):
        status = 0
        t = t0
        for _ in range(k):
            status |= step(fn, component, t, h, 1)
            t += h
        return status

    out = {}
    k = 20000
    h = cosim.dt
    for model, inst in zip(("Structure", "Actuator", "Specimen"), cosim.instances, strict=True):
        steps(0, 0, 0.0, h, 0)  # compiled before it is timed (no call made)
        fn = ctypes.cast(inst.do_step, ctypes.c_void_p).value
        t = [0.0]  # the instances were just configured: their clocks are at 0

        def run(inst=inst, fn=fn, t=t):
            assert steps(fn, inst.component.value, t[0], h, k) == 0
            t[0] += k * h

        out[model] = 1e6 * best(run, reps) / k
    return out


def fast_child(lanes: int, duration: float, reps: int) -> dict:
    """One L with the fast step as RTHS_FMI_FAST_STEP says, native in the same process."""
    from rths.fmi.lanemaster import LaneEngine
    from rths.simulation.native import NativeEngine

    syst = systems(lanes, duration)
    n = len(syst[0].ground_acceleration)
    limits = [10.0] * lanes
    engine = LaneEngine(lanes)
    got = engine.run_many(syst, limits=limits)  # extraction, JIT
    t_lanes = best(lambda: engine.run_many(syst, limits=limits), reps)
    native = NativeEngine()
    want = [native.run(s, limit=10.0) for s in syst]
    t_native = best(lambda: [native.run(s, limit=10.0) for s in syst], reps)
    cosim = engine.system()
    cosim.configure(syst)
    return {
        "us": 1e6 * t_lanes / (lanes * n),
        "native_us": 1e6 * t_native / (lanes * n),
        "identical": [a.summary for a in got] == [w.summary for w in want],
        "do_step": do_step_costs(cosim, reps),
        "load": os.getloadavg()[0],
    }


def fast_table(lane_counts, duration: float, reps: int) -> None:
    print(
        f"\nLane FMUs with the compiled fmi2DoStep (fast step), {duration:g} s records: "
        "us per lane per run-step"
    )
    head = f"{'L':>4} {'native':>7} {'fast off':>16} {'fast on':>16} {'speed-up':>9} {'same':>5}"
    print(head + f" {'load':>5}")
    print("-" * (len(head) + 6))
    steps = []
    for lanes in lane_counts:
        rows = {}
        for fast in ("0", "1"):
            command = [sys.executable, __file__, "--fast-child", str(lanes)]
            command += ["--duration", str(duration), "--reps", str(reps)]
            env = dict(os.environ, RTHS_FMI_FAST_STEP=fast)
            proc = subprocess.run(command, capture_output=True, text=True, env=env)
            if proc.returncode != 0:
                raise SystemExit(proc.stderr[-3000:])
            rows[fast] = json.loads(proc.stdout.splitlines()[-1])
        off, on = rows["0"], rows["1"]
        line = f"{lanes:>4} {on['native_us']:>7.3f}"
        for r in (off, on):
            line += f" {r['us']:>7.3f} ({r['us'] / r['native_us']:>5.1f}x)"
        same = off["identical"] and on["identical"]
        line += (
            f" {off['us'] / on['us']:>8.2f}x {str(same):>5} {max(off['load'], on['load']):>5.2f}"
        )
        print(line)
        steps.append((lanes, off, on))
    print("((Nx): against the native engine timed in the same process; speed-up: off / on)")
    if all(off["do_step"] and on["do_step"] for _, off, on in steps):
        print("\nfmi2DoStep alone, from compiled code, lanes at rest: us per call (off / on)")
        models = list(steps[0][1]["do_step"])
        print(f"{'L':>4}" + "".join(f" {m:>20}" for m in models) + f" {'native run-step x L':>20}")
        for lanes, off, on in steps:
            line = f"{lanes:>4}"
            for m in models:
                line += f" {off['do_step'][m]:>9.3f} / {on['do_step'][m]:>7.3f}"
            print(line + f" {on['native_us'] * lanes:>20.3f}")


def child(lanes: int, variant: str, duration: float, reps: int) -> dict:
    """One L, one variant (stock or bridged), with native in the same process."""
    from rths.fmi.lanefmus import ensure_lane_fmus
    from rths.fmi.lanemaster import LaneEngine
    from rths.simulation.native import NativeEngine

    fmus = ensure_lane_fmus(lanes)
    if variant != "stock":
        fmus = bridged_set(fmus, lane_buffers=variant != "lists")
    syst = systems(lanes, duration)
    n = len(syst[0].ground_acceleration)
    limits = [10.0] * lanes
    engine = LaneEngine(lanes, fmus=fmus)
    engine.system()  # instantiated: the slave modules are loaded
    if variant == "views":  # no direct store: the next configure() takes the methods
        package = f"rths_lanes_structure_l{lanes}_physics.lanes_support"
        sys.modules[package].LaneSlave.fmi_real_store = None
    got = engine.run_many(syst, limits=limits)  # extraction, JIT
    t_lanes = best(lambda: engine.run_many(syst, limits=limits), reps)
    native = NativeEngine()
    want = [native.run(s, limit=10.0) for s in syst]
    t_native = best(lambda: [native.run(s, limit=10.0) for s in syst], reps)
    same = [a.summary for a in got] == [w.summary for w in want]
    cosim = engine.system()
    cosim.configure(syst)
    costs = call_costs(cosim, lanes, reps)
    return {
        "calls": costs,
        "us": 1e6 * t_lanes / (lanes * n),
        "native_us": 1e6 * t_native / (lanes * n),
        "identical": same,
        "load": os.getloadavg()[0],
    }


def single_figures(duration: float, reps: int) -> dict:
    from rths.fmi.build import ensure_fmus
    from rths.fmi.engine import FmuEngine
    from rths.simulation.native import NativeEngine

    stock = ensure_fmus()
    stock = {m: stock[m] for m in ("Structure", "Actuator", "Specimen")}
    bridged = bridged_set(stock, lane_buffers=False)
    (s,) = systems(1, duration)
    n = len(s.ground_acceleration)
    out = {}
    native = NativeEngine()
    native.run(s, limit=10.0)
    out["native"] = 1e6 * best(lambda: native.run(s, limit=10.0), reps) / n
    summaries = []
    for label, fmus in (("stock", stock), ("bridged", bridged)):
        for compiled in (True, False):
            engine = FmuEngine(fmus=fmus)
            cosim = engine.system()
            cosim.compiled = compiled and cosim.compiled
            summaries.append(engine.run(s, limit=10.0).summary)
            key = f"{label}-{'compiled' if cosim.compiled else 'python'}"
            out[key] = 1e6 * best(lambda e=engine: e.run(s, limit=10.0), reps) / n
    out["identical"] = all(x == summaries[0] for x in summaries)
    out["load"] = os.getloadavg()[0]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0, help="record length [s]")
    parser.add_argument("--lanes", default="1,8,64", help="lane counts, comma-separated")
    parser.add_argument("--reps", type=int, default=3, help="repetitions (best is kept)")
    parser.add_argument(
        "--fast-only", action="store_true", help="only the fast-step (compiled doStep) tables"
    )
    parser.add_argument("--child", nargs=2, metavar=("L", "VARIANT"), help=argparse.SUPPRESS)
    parser.add_argument("--fast-child", type=int, metavar="L", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.fast_child:
        print(json.dumps(fast_child(args.fast_child, args.duration, args.reps)))
        return
    if args.child:
        lanes, variant = int(args.child[0]), args.child[1]
        print(json.dumps(child(lanes, variant, args.duration, args.reps)))
        return

    print(f"load average at start: {os.getloadavg()[0]:.2f} (2 cores, shared)")
    lane_counts = [int(x) for x in args.lanes.split(",")]
    fast_table(lane_counts, args.duration, args.reps)
    if args.fast_only:
        return
    print(f"\nLane FMUs, {args.duration:g} s records at 1024 Hz: us per lane per run-step")
    variants = ("stock", "lists", "views", "direct")
    head = f"{'L':>4} {'native':>7}" + "".join(f" {v:>15}" for v in variants)
    head += f" {'speed-up':>9} {'same':>5} {'load':>5}"
    print(head)
    print("-" * len(head))
    table = []
    for lanes in [int(x) for x in args.lanes.split(",")]:
        rows = {}
        for variant in variants:
            command = [
                sys.executable,
                __file__,
                "--child",
                str(lanes),
                variant,
                "--duration",
                str(args.duration),
                "--reps",
                str(args.reps),
            ]
            proc = subprocess.run(command, capture_output=True, text=True)
            if proc.returncode != 0:
                raise SystemExit(proc.stderr[-3000:])
            rows[variant] = json.loads(proc.stdout.splitlines()[-1])
        line = f"{lanes:>4} {rows['direct']['native_us']:>7.3f}"
        for v in variants:
            r = rows[v]
            line += f" {r['us']:>6.3f} ({r['us'] / r['native_us']:>5.1f}x)"
        same = all(r["identical"] for r in rows.values())
        line += f" {rows['stock']['us'] / rows['direct']['us']:>8.2f}x {str(same):>5}"
        print(line + f" {max(r['load'] for r in rows.values()):>5.2f}")
        table.append((lanes, {v: rows[v]["calls"] for v in variants}))
    print(
        "(us per lane-step; (Nx): against the native engine timed in the same process;"
        " speed-up: stock / direct)"
    )
    if all(all(c is not None for c in row.values()) for _, row in table):
        print("\nOne FMI call from compiled code (numba, no ctypes): us per call")
        print(f"{'L':>4} {'call':>18}" + "".join(f" {v:>8}" for v in variants))
        for lanes, row in table:
            for label, what in (
                ("set", f"SetReal {2 * lanes} values"),
                ("get", f"GetReal {lanes}"),
            ):
                print(
                    f"{lanes:>4} {what:>18}" + "".join(f" {row[v][label]:>8.3f}" for v in variants)
                )

    t0 = time.perf_counter()
    single = single_figures(min(args.duration, 5.0), args.reps)
    print(f"\nSingle-system FMUs ({min(args.duration, 5.0):g} s record): us per run-step")
    print(f"{'master':>10} {'stock':>8} {'bridged':>8} {'speed-up':>9}")
    for master in ("compiled", "python"):
        a, b = single.get(f"stock-{master}"), single.get(f"bridged-{master}")
        if a is not None and b is not None:
            print(f"{master:>10} {a:>8.2f} {b:>8.2f} {a / b:>8.2f}x")
    print(
        f"native {single['native']:.3f} us/step; all summaries identical: "
        f"{single['identical']}; load {single['load']:.2f}; {time.perf_counter() - t0:.0f} s"
    )


if __name__ == "__main__":
    main()
