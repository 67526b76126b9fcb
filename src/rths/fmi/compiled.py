"""The co-simulation step loop compiled by numba, calling the FMI C functions directly.

:meth:`rths.fmi.master.CosimSystem._loop` makes nine ctypes calls per
communication step from Python; with C FMUs (which cost ~nothing) that
Python work is the whole cost of a step. :func:`compiled_loop` is the same
loop, statement for statement, compiled by numba: fmpy still loads,
instantiates, validates and initialises the FMUs
(:meth:`~rths.fmi.master.CosimSystem.configure`), then the compiled loop
receives each FMU's ``fmi2SetReal``/``fmi2DoStep``/``fmi2GetReal`` as raw
function addresses (read from the loaded library), the component pointers,
the value-reference arrays and the master's shared value buffer, and calls
them through a numba intrinsic (an ``inttoptr`` to the FMI 2.0 prototype and
an indirect call: no ctypes, no per-FMU compilation, the compiled code is
cached on disk).

Same results
------------
The compiled loop does exactly what ``_loop`` does, in the same order, with
the same floating-point operations (abs, comparisons, the two sums in the
same order; numba does not reorder or contract without ``fastmath``), so its
summaries and histories are identical bit for bit (tests/test_compiled_master.py).
The stability rule, the divergence check of a refused structure step
(:meth:`~rths.fmi.master.CosimSystem._diverged`) and the error reporting are
the same: a status > fmi2Warning stops the loop, which returns the failing
instance, function, status and time; Python then raises through
:meth:`rths.fmi.instance.FmuInstance.fail` as ``_loop`` does.

FMI 3.0
-------
An FMI 3.0 instance hands the loop three numba ``cfunc`` shims with the FMI
2.0 signatures (:func:`fmi3_shims`) and, as its "component", the address of
a small block (:data:`SHIM_SLOTS` int64: the fmi3Instance, the addresses of
its ``fmi3SetFloat64``, ``fmi3GetFloat64``, ``fmi3DoStep``, and scratch
space for fmi3DoStep's out-arguments). The shims call the FMI 3.0 functions
(nValues = nValueReferences: scalars only; noSetFMUStatePriorToCurrentPoint
true) and turn a step that sets terminateSimulation or earlyReturn into the
status :data:`rths.fmi.instance.STEP_ENDED` (+1 for earlyReturn). The
compiled loop and ``_loop`` (through ctypes) then call the same C code.

The GIL
-------
The loop runs holding the GIL (numba's default), like ``_loop`` calling
through :class:`ctypes.PyDLL`: pythonfmu's FMUs take the GIL inside every
call with ``PyGILState_Ensure``, which is reentrant, and the FMUs' Python
code may still let other threads run between bytecodes as usual.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass

import numpy as np

try:  # numba is a dependency of rths, but the FMU engine does not need it
    from llvmlite import ir
    from numba import njit, types
    from numba.extending import intrinsic

    AVAILABLE = True
except ImportError:  # pragma: no cover - numba is installed with rths
    AVAILABLE = False

#: Roles of the failure codes the compiled loop returns.
ROLES = ("structure", "actuator", "specimen", "groundmotion")
#: FMI function names of the failure codes (as ``_loop`` names them).
FUNCTIONS = (
    "fmi2SetReal",
    "fmi2GetReal",
    "fmi2DoStep",
    "fmi2SetReal/fmi2GetReal",
    "fmi2DoStep/fmi2GetReal",
)
_SET, _GET, _STEP, _SET_GET, _STEP_GET = range(5)
# indices of the integer results
_R_STEPS, _R_STABLE, _R_NX, _R_NV, _R_FAIL_ROLE, _R_FAIL_FUNC, _R_FAIL_STATUS, _R_DIVERGED = range(
    8
)
# indices of the float results
_F_PEAK_X, _F_PEAK_XM, _F_PEAK_R, _F_PEAK_Z, _F_MAX_ERR, _F_SUM_E2, _F_SUM_X2, _F_TIME = range(8)

_SIZE_BITS = 8 * ctypes.sizeof(ctypes.c_size_t)
#: int64 slots of an FMI 3.0 shim block: instance, set, get, doStep, the three
#: fmi3Boolean out-arguments (bytes of slot 4), lastSuccessfulTime (slot 5).
SHIM_SLOTS = 6


def function_address(library, name: str) -> int:
    """The address [int] of the exported C function ``name`` of a loaded ctypes library."""
    return int(ctypes.cast(getattr(library, name), ctypes.c_void_p).value)


if AVAILABLE:

    @intrinsic
    def _fmi2_real(typingctx, fn, component, vrs, nvr, values):
        """``fmi2Status fn(fmi2Component, const fmi2ValueReference*, size_t, fmi2Real*)``
        called at address ``fn`` (all arguments integers: addresses and the count)."""
        sig = types.int32(fn, component, vrs, nvr, values)

        def codegen(context, builder, signature, args):
            i8p = ir.IntType(8).as_pointer()
            u32p = ir.IntType(32).as_pointer()
            f64p = ir.DoubleType().as_pointer()
            size = ir.IntType(_SIZE_BITS)
            fnty = ir.FunctionType(ir.IntType(32), [i8p, u32p, size, f64p])
            a = [
                context.cast(builder, v, t, types.int64)
                for v, t in zip(args, signature.args, strict=True)
            ]
            f = builder.inttoptr(a[0], fnty.as_pointer())
            return builder.call(
                f,
                [
                    builder.inttoptr(a[1], i8p),
                    builder.inttoptr(a[2], u32p),
                    builder.trunc(a[3], size) if _SIZE_BITS < 64 else a[3],
                    builder.inttoptr(a[4], f64p),
                ],
            )

        return sig, codegen

    @intrinsic
    def _fmi2_do_step(typingctx, fn, component, t, h, flag):
        """``fmi2Status fn(fmi2Component, fmi2Real t, fmi2Real h, fmi2Boolean)`` at ``fn``."""
        sig = types.int32(fn, component, t, h, flag)

        def codegen(context, builder, signature, args):
            i8p = ir.IntType(8).as_pointer()
            f64 = ir.DoubleType()
            i32 = ir.IntType(32)
            fnty = ir.FunctionType(i32, [i8p, f64, f64, i32])
            fa = context.cast(builder, args[0], signature.args[0], types.int64)
            ca = context.cast(builder, args[1], signature.args[1], types.int64)
            tt = context.cast(builder, args[2], signature.args[2], types.float64)
            hh = context.cast(builder, args[3], signature.args[3], types.float64)
            ff = context.cast(builder, args[4], signature.args[4], types.int32)
            f = builder.inttoptr(fa, fnty.as_pointer())
            return builder.call(f, [builder.inttoptr(ca, i8p), tt, hh, ff])

        return sig, codegen

    @intrinsic
    def _fmi3_real(typingctx, fn, component, vrs, nvr, values):
        """``fmi3Status fn(fmi3Instance, const fmi3ValueReference*, size_t nvr,
        fmi3Float64*, size_t nValues)`` at ``fn`` with nValues = nvr (scalars)."""
        sig = types.int32(fn, component, vrs, nvr, values)

        def codegen(context, builder, signature, args):
            i8p = ir.IntType(8).as_pointer()
            u32p = ir.IntType(32).as_pointer()
            f64p = ir.DoubleType().as_pointer()
            size = ir.IntType(_SIZE_BITS)
            fnty = ir.FunctionType(ir.IntType(32), [i8p, u32p, size, f64p, size])
            a = [
                context.cast(builder, v, t, types.int64)
                for v, t in zip(args, signature.args, strict=True)
            ]
            n = builder.trunc(a[3], size) if _SIZE_BITS < 64 else a[3]
            f = builder.inttoptr(a[0], fnty.as_pointer())
            return builder.call(
                f,
                [
                    builder.inttoptr(a[1], i8p),
                    builder.inttoptr(a[2], u32p),
                    n,
                    builder.inttoptr(a[4], f64p),
                    n,
                ],
            )

        return sig, codegen

    @intrinsic
    def _fmi3_do_step(typingctx, fn, component, t, h, scratch):
        """``fmi3DoStep(instance, t, h, true, &event, &terminate, &early, &last)`` at
        ``fn``; the out-arguments are bytes 0-2 and bytes 8-15 at ``scratch``."""
        sig = types.int32(fn, component, t, h, scratch)

        def codegen(context, builder, signature, args):
            i8 = ir.IntType(8)
            i8p = i8.as_pointer()
            f64 = ir.DoubleType()
            fnty = ir.FunctionType(
                ir.IntType(32), [i8p, f64, f64, i8, i8p, i8p, i8p, f64.as_pointer()]
            )
            fa = context.cast(builder, args[0], signature.args[0], types.int64)
            ca = context.cast(builder, args[1], signature.args[1], types.int64)
            tt = context.cast(builder, args[2], signature.args[2], types.float64)
            hh = context.cast(builder, args[3], signature.args[3], types.float64)
            sa = context.cast(builder, args[4], signature.args[4], types.int64)
            out = [
                builder.inttoptr(builder.add(sa, ir.Constant(sa.type, k)), i8p) for k in (0, 1, 2)
            ]
            last = builder.inttoptr(builder.add(sa, ir.Constant(sa.type, 8)), f64.as_pointer())
            f = builder.inttoptr(fa, fnty.as_pointer())
            one = ir.Constant(i8, 1)  # noSetFMUStatePriorToCurrentPoint: rths never goes back
            return builder.call(f, [builder.inttoptr(ca, i8p), tt, hh, one, *out, last])

        return sig, codegen

    @intrinsic
    def _peek_i64(typingctx, address):
        """The int64 at ``address``."""
        sig = types.int64(address)

        def codegen(context, builder, signature, args):
            a = context.cast(builder, args[0], signature.args[0], types.int64)
            return builder.load(builder.inttoptr(a, ir.IntType(64).as_pointer()))

        return sig, codegen

    @intrinsic
    def _peek_u8(typingctx, address):
        """The byte at ``address`` (an fmi3Boolean), as int64."""
        sig = types.int64(address)

        def codegen(context, builder, signature, args):
            a = context.cast(builder, args[0], signature.args[0], types.int64)
            byte = builder.load(builder.inttoptr(a, ir.IntType(8).as_pointer()))
            return builder.zext(byte, ir.IntType(64))

        return sig, codegen

    @njit(cache=True)
    def _run(
        fn, comp, vr, nvr, buf, ag, has_g, n, jacobi, exact, compare, record, limit, h, hist, va
    ):
        """The loop of ``CosimSystem._loop``; see there. Arguments:

        fn[4, 3] int64   set/get/doStep addresses by role (S, A, P, G)
        comp[4] int64    component pointers
        vr[10] int64     addresses of the value-reference arrays
                         (S in, S x, S v a, A in, A out, P in, P out) and vr[7] S a,
                         vr[8] G, vr[9] the actuator's optional restoring_force input
        nvr[10] int64    their lengths (0: the variable is absent)
        buf[8] float64   the master's shared buffer (slots of CosimSystem.buffer)
        hist[5, n]       x, x_m, r, v, a when ``record`` (v, a pre-filled with NaN)
        Returns (ints[8], floats[8]).
        """
        ints = np.zeros(8, np.int64)
        flo = np.zeros(8, np.float64)
        ints[_R_FAIL_ROLE] = -1
        base = buf.ctypes.data
        p0 = base
        p1 = base + 8
        p3 = base + 24
        p4 = base + 32
        # v, a are read into slots 5-6, or a alone into slot 6 (no velocity output)
        p5 = base + 8 * va
        p7 = base + 56
        sS, gS, dS = fn[0, 0], fn[0, 1], fn[0, 2]
        sA, gA, dA = fn[1, 0], fn[1, 1], fn[1, 2]
        sP, gP, dP = fn[2, 0], fn[2, 1], fn[2, 2]
        gG, dG = fn[3, 1], fn[3, 2]
        cS, cA, cP, cG = comp[0], comp[1], comp[2], comp[3]
        vAr, nAr = vr[9], nvr[9]
        force = nAr > 0
        vSin, vSx, vSva, vAin, vAout, vPin, vPout, vSa, vG = (
            vr[0],
            vr[1],
            vr[2],
            vr[3],
            vr[4],
            vr[5],
            vr[6],
            vr[7],
            vr[8],
        )
        nSin, nSx, nSva, nAin, nAout, nPin, nPout, nSa, nG = (
            nvr[0],
            nvr[1],
            nvr[2],
            nvr[3],
            nvr[4],
            nvr[5],
            nvr[6],
            nvr[7],
            nvr[8],
        )
        inf = np.inf
        fail_role = -1
        fail_func = 0
        fail_status = 0
        fail_t = 0.0

        # t_0: the outputs after initialisation
        s = _fmi2_real(gS, cS, vSx, nSx, p3)
        if s > 1:
            fail_role, fail_func, fail_status = 0, _GET, s
        if fail_role < 0:
            s = _fmi2_real(gA, cA, vAout, nAout, p4)
            if s > 1:
                fail_role, fail_func, fail_status = 1, _GET, s
        if fail_role < 0:
            s = _fmi2_real(gP, cP, vPout, nPout, p1)
            if s > 1:
                fail_role, fail_func, fail_status = 2, _GET, s
        if fail_role < 0:
            if has_g:
                s = _fmi2_real(gG, cG, vG, nG, p0)
                if s > 1:
                    fail_role, fail_func, fail_status = 3, _GET, s
            else:
                buf[0] = ag[0]
        if fail_role >= 0:
            ints[_R_FAIL_ROLE] = fail_role
            ints[_R_FAIL_FUNC] = fail_func
            ints[_R_FAIL_STATUS] = fail_status
            return ints, flo
        nx = 0
        nv = 0
        if record:
            hist[0, 0] = buf[3]
            hist[1, 0] = buf[4]
            hist[2, 0] = 0.0
            nx = 1
        peak_x = 0.0
        peak_xm = 0.0
        peak_r = 0.0
        peak_z = 0.0
        max_err = 0.0
        sum_e2 = 0.0
        sum_x2 = 0.0
        # values of the previous step, committed once its acceleration is known finite
        cx = 0.0
        cxm = 0.0
        cr = 0.0
        cz = 0.0
        ce = 0.0
        cex = 0.0
        stable = True
        steps = n
        diverged = False
        completed = True
        for i in range(1, n):
            t = (i - 1) * h
            if record:
                # v, a at t_{i-1} from the inputs just placed: the native engine's state
                if _fmi2_real(sS, cS, vSin, nSin, p0) > 1 or _fmi2_real(gS, cS, vSva, nSva, p5) > 1:
                    fail_role, fail_func, fail_status, fail_t = 0, _SET_GET, 2, t
                    break
                hist[3, nv] = buf[5]
                hist[4, nv] = buf[6]
                nv += 1
            # S doStep's status is kept apart: a refused step may be the divergence
            step_status = 0
            if jacobi:
                # every FMU reads the others' outputs at t_{i-1}, then all step
                s = _fmi2_real(sS, cS, vSin, nSin, p0)
                if s > 1:
                    fail_role, fail_func, fail_status, fail_t = 0, _SET, s, t
                    break
                s = _fmi2_real(sA, cA, vAin, nAin, p3)
                if s > 1:
                    fail_role, fail_func, fail_status, fail_t = 1, _SET, s, t
                    break
                if force:
                    s = _fmi2_real(sA, cA, vAr, nAr, p1)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 1, _SET, s, t
                        break
                s = _fmi2_real(sP, cP, vPin, nPin, p4)
                if s > 1:
                    fail_role, fail_func, fail_status, fail_t = 2, _SET, s, t
                    break
                step_status = _fmi2_do_step(dS, cS, t, h, 1)
                if step_status <= 1:
                    s = _fmi2_do_step(dA, cA, t, h, 1)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 1, _STEP, s, t
                        break
                    s = _fmi2_do_step(dP, cP, t, h, 1)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 2, _STEP, s, t
                        break
                    s = _fmi2_real(gS, cS, vSx, nSx, p3)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 0, _GET, s, t
                        break
                    s = _fmi2_real(gA, cA, vAout, nAout, p4)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 1, _GET, s, t
                        break
                    s = _fmi2_real(gP, cP, vPout, nPout, p1)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 2, _GET, s, t
                        break
            else:
                # Gauss-Seidel: structure -> actuator -> specimen within the step
                s = _fmi2_real(sS, cS, vSin, nSin, p0)
                if s > 1:
                    fail_role, fail_func, fail_status, fail_t = 0, _SET, s, t
                    break
                step_status = _fmi2_do_step(dS, cS, t, h, 1)
                if step_status <= 1:
                    s = _fmi2_real(gS, cS, vSx, nSx, p3)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 0, _GET, s, t
                        break
                    s = _fmi2_real(sA, cA, vAin, nAin, p3)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 1, _SET, s, t
                        break
                    if force:
                        s = _fmi2_real(sA, cA, vAr, nAr, p1)
                        if s > 1:
                            fail_role, fail_func, fail_status, fail_t = 1, _SET, s, t
                            break
                    s = _fmi2_do_step(dA, cA, t, h, 1)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 1, _STEP, s, t
                        break
                    s = _fmi2_real(gA, cA, vAout, nAout, p4)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 1, _GET, s, t
                        break
                    s = _fmi2_real(sP, cP, vPin, nPin, p4)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 2, _SET, s, t
                        break
                    s = _fmi2_do_step(dP, cP, t, h, 1)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 2, _STEP, s, t
                        break
                    s = _fmi2_real(gP, cP, vPout, nPout, p1)
                    if s > 1:
                        fail_role, fail_func, fail_status, fail_t = 2, _GET, s, t
                        break
            if step_status > 1:
                # CosimSystem._diverged: a non-finite acceleration at t_{i-1} with
                # finite inputs is the native engine's instability, not an error
                if (
                    math.isfinite(buf[0])
                    and math.isfinite(buf[1])
                    and _fmi2_real(gS, cS, vSa, nSa, p7) <= 1
                    and not math.isfinite(buf[7])
                ):
                    diverged = True
                    stable = False
                    steps = i
                    completed = False
                    break
                fail_role, fail_func, fail_status, fail_t = 0, _STEP, step_status, t
                break
            # the structure stepped: the acceleration at t_{i-1} was finite, so step
            # i-1 counts (the native engine's order of checks)
            if cx > peak_x:
                peak_x = cx
            if cxm > peak_xm:
                peak_xm = cxm
            if cr > peak_r:
                peak_r = cr
            if cz > peak_z:
                peak_z = cz
            if ce > max_err:
                max_err = ce
            sum_e2 += ce * ce
            sum_x2 += cex
            x = buf[3]
            xm = buf[4]
            r = buf[1]
            if record:
                hist[0, nx] = x
                hist[1, nx] = xm
                hist[2, nx] = r
                nx += 1
            if not (abs(x) <= limit and abs(r) < inf):
                stable = False
                steps = i + 1
                completed = False
                if record:
                    # v, a of the failed step, as the native engine records them
                    if not has_g:
                        buf[0] = ag[i]
                    elif _fmi2_do_step(dG, cG, t, h, 1) > 1 or _fmi2_real(gG, cG, vG, nG, p0) > 1:
                        fail_role, fail_func, fail_status, fail_t = 3, _STEP_GET, 2, t
                        break
                    if (
                        _fmi2_real(sS, cS, vSin, nSin, p0) <= 1
                        and _fmi2_real(gS, cS, vSva, nSva, p5) <= 1
                    ):
                        hist[3, nv] = buf[5]
                        hist[4, nv] = buf[6]
                        nv += 1
                break
            cx = abs(x)
            cxm = abs(xm)
            cr = abs(r)
            cz = abs(buf[2])
            if compare:
                xe = exact[i]
                ce = abs(x - xe)
                cex = xe * xe
            # a_g at t_i for the structure's next step
            if not has_g:
                buf[0] = ag[i]
            else:
                s = _fmi2_do_step(dG, cG, t, h, 1)
                if s > 1:
                    fail_role, fail_func, fail_status, fail_t = 3, _STEP, s, t
                    break
                s = _fmi2_real(gG, cG, vG, nG, p0)
                if s > 1:
                    fail_role, fail_func, fail_status, fail_t = 3, _GET, s, t
                    break
        if fail_role < 0 and completed:
            # the last step's acceleration (the native engine checks it too)
            t = (n - 1) * h
            if _fmi2_real(sS, cS, vSin, nSin, p0) > 1 or _fmi2_real(gS, cS, vSva, nSva, p5) > 1:
                fail_role, fail_func, fail_status, fail_t = 0, _SET_GET, 2, t
            else:
                if record:
                    hist[3, nv] = buf[5]
                    hist[4, nv] = buf[6]
                    nv += 1
                if math.isfinite(buf[6]):
                    if cx > peak_x:
                        peak_x = cx
                    if cxm > peak_xm:
                        peak_xm = cxm
                    if cr > peak_r:
                        peak_r = cr
                    if cz > peak_z:
                        peak_z = cz
                    if ce > max_err:
                        max_err = ce
                    sum_e2 += ce * ce
                    sum_x2 += cex
                else:
                    stable = False
        ints[_R_STEPS] = steps
        ints[_R_STABLE] = 1 if stable else 0
        ints[_R_NX] = nx
        ints[_R_NV] = nv
        ints[_R_FAIL_ROLE] = fail_role
        ints[_R_FAIL_FUNC] = fail_func
        ints[_R_FAIL_STATUS] = fail_status
        ints[_R_DIVERGED] = 1 if diverged else 0
        flo[_F_PEAK_X] = peak_x
        flo[_F_PEAK_XM] = peak_xm
        flo[_F_PEAK_R] = peak_r
        flo[_F_PEAK_Z] = peak_z
        flo[_F_MAX_ERR] = max_err
        flo[_F_SUM_E2] = sum_e2
        flo[_F_SUM_X2] = sum_x2
        flo[_F_TIME] = fail_t
        return ints, flo


@dataclass
class LoopResult:
    """What :func:`compiled_loop` returns (the master turns it into a ``CosimRun``).

    Attributes
    ----------
    steps : int
    stable : bool
    peaks : tuple of float
        peak |x|, |x_m|, |r|, |z| [m, m, N, m].
    max_abs_error, sum_sq_error, sum_sq_exact : float
    diverged : bool
        The structure refused a step because its acceleration diverged.
    history : dict of numpy.ndarray or None
        As ``_loop`` builds them, already trimmed.
    """

    steps: int
    stable: bool
    peaks: tuple
    max_abs_error: float
    sum_sq_error: float
    sum_sq_exact: float
    diverged: bool
    history: dict | None


_REAL3 = "int32(int64, int64, int64, int64)"
_STEP3 = "int32(int64, float64, float64, int32)"


def fmi3_shims():
    """``(set_real, get_real, do_step)``: ctypes function pointers (GIL kept) of
    the numba cfuncs with the FMI 2.0 signatures over an FMI 3.0 shim block
    (see the module doc); None without numba or with ``RTHS_PURE_PYTHON``.

    Arguments are passed as 64-bit integers where the callers pass pointers and
    ``size_t``: the same registers on the 64-bit platforms rths runs on.
    """
    from ..physics import _kernel

    if not AVAILABLE or _kernel.PURE_PYTHON or _SIZE_BITS != 64:
        return None
    return _shims()


_SHIMS = None


def _shims():
    global _SHIMS
    if _SHIMS is not None:
        return _SHIMS
    from numba import cfunc

    from .instance import STEP_ENDED

    @cfunc(_REAL3, cache=True)
    def set3(c, vrs, nvr, values):
        return _fmi3_real(_peek_i64(c + 8), _peek_i64(c), vrs, nvr, values)

    @cfunc(_REAL3, cache=True)
    def get3(c, vrs, nvr, values):
        return _fmi3_real(_peek_i64(c + 16), _peek_i64(c), vrs, nvr, values)

    @cfunc(_STEP3, cache=True)
    def step3(c, t, h, flag):
        s = _fmi3_do_step(_peek_i64(c + 24), _peek_i64(c), t, h, c + 32)
        if s <= 1:
            if _peek_u8(c + 33) != 0:  # terminateSimulation
                return STEP_ENDED
            if _peek_u8(c + 34) != 0:  # earlyReturn
                return STEP_ENDED + 1
        return s

    vp, size = ctypes.c_void_p, ctypes.c_size_t
    real = ctypes.PYFUNCTYPE(ctypes.c_int, vp, vp, size, vp)
    step = ctypes.PYFUNCTYPE(ctypes.c_int, vp, ctypes.c_double, ctypes.c_double, ctypes.c_int)
    # the cfunc objects stay referenced: their code must outlive the pointers
    _SHIMS = (real(set3.address), real(get3.address), step(step3.address), (set3, get3, step3))
    return _SHIMS


class LoopPlan:
    """The compiled loop's arguments that do not change between runs of a system.

    Built once per :class:`~rths.fmi.master.CosimSystem` (the component
    pointers are read at every run: an instance replaced after a failure has
    a new one).
    """

    def __init__(self, cosim):
        self.cosim = cosim
        roles = [cosim.structure, cosim.actuator, cosim.specimen, cosim.groundmotion]
        self.fn = np.zeros((4, 3), np.int64)
        for k, inst in enumerate(roles):
            if inst is None:
                continue
            for j, f in enumerate((inst.set_real, inst.get_real, inst.do_step)):
                self.fn[k, j] = ctypes.cast(f, ctypes.c_void_p).value
        refs = [
            cosim._vr_s_in,
            cosim._vr_s_x,
            cosim._vr_s_va,
            cosim._vr_a_in,
            cosim._vr_a_out,
            cosim._vr_p_in,
            cosim._vr_p_out,
            cosim._vr_s_a,
            getattr(cosim, "_vr_g", None),
            cosim._vr_a_r,
        ]
        self._refs = refs  # the arrays the addresses point into stay alive
        self.vr = np.zeros(10, np.int64)
        self.nvr = np.zeros(10, np.int64)
        for k, ref in enumerate(refs):
            if ref is not None:
                array, size = ref
                self.vr[k] = ctypes.addressof(array)
                self.nvr[k] = size.value
        # a numpy view of the master's ctypes buffer: the same memory
        self.buf = np.ctypeslib.as_array(cosim.buffer)
        self.has_g = cosim.groundmotion is not None
        self.va = int(cosim._p_va)  # buffer slot the structure's (v, a) or (a) is read into

    def components(self) -> np.ndarray:
        roles = [self.cosim.structure, self.cosim.actuator, self.cosim.specimen]
        roles.append(self.cosim.groundmotion)
        return np.array(
            [0 if inst is None else int(inst.component.value or 0) for inst in roles], np.int64
        )


_EMPTY = np.zeros(0, np.float64)


def compiled_loop(
    plan: LoopPlan,
    ag: np.ndarray | None,
    n: int,
    jacobi: bool,
    exact: np.ndarray | None,
    record: bool,
    limit: float,
    dt: float,
) -> LoopResult:
    """Run the compiled loop; raise :class:`~rths.fmi.instance.CosimError` as ``_loop`` does.

    Parameters
    ----------
    plan : LoopPlan
    ag : numpy.ndarray or None
        Ground acceleration [m/s2] (None with a GroundMotion FMU).
    n : int
        Communication points.
    jacobi : bool
    exact : numpy.ndarray or None
        Reference displacement [m] of length ``n`` (None: no error sums).
    record : bool
    limit : float
        [m]
    dt : float
        Communication step [s].
    """
    hist = np.full((5, n), math.nan) if record else np.zeros((5, 0))
    ag_arr = _EMPTY if ag is None else np.ascontiguousarray(ag, dtype=np.float64)
    ex = _EMPTY if exact is None else np.ascontiguousarray(exact, dtype=np.float64)
    ints, flo = _run(
        plan.fn,
        plan.components(),
        plan.vr,
        plan.nvr,
        plan.buf,
        ag_arr,
        plan.has_g,
        int(n),
        bool(jacobi),
        ex,
        exact is not None,
        bool(record),
        float(limit),
        float(dt),
        hist,
        plan.va,
    )
    role = int(ints[_R_FAIL_ROLE])
    if role >= 0:
        inst = getattr(plan.cosim, ROLES[role])
        raise inst.fail(FUNCTIONS[int(ints[_R_FAIL_FUNC])], int(ints[_R_FAIL_STATUS]), flo[_F_TIME])
    steps = int(ints[_R_STEPS])
    stable = bool(ints[_R_STABLE])
    diverged = bool(ints[_R_DIVERGED])
    if diverged:
        # as CosimSystem._diverged: the instance refuses further steps
        S = plan.cosim.structure
        S.failed = True
        S.log.clear()
    history = None
    if record:
        nx, nv = int(ints[_R_NX]), int(ints[_R_NV])
        if stable:
            kx, kv = nx, nv
        else:
            kx, kv = min(nx, steps), steps  # v, a beyond nv are NaN, as _loop pads them
        history = {
            "displacement": hist[0, :kx].copy(),
            "measured_displacement": hist[1, :kx].copy(),
            "restoring_force": hist[2, :kx].copy(),
            "velocity": hist[3, :kv].copy(),
            "acceleration": hist[4, :kv].copy(),
        }
    return LoopResult(
        steps=steps,
        stable=stable,
        peaks=(flo[_F_PEAK_X], flo[_F_PEAK_XM], flo[_F_PEAK_R], flo[_F_PEAK_Z]),
        max_abs_error=float(flo[_F_MAX_ERR]),
        sum_sq_error=float(flo[_F_SUM_E2]),
        sum_sq_exact=float(flo[_F_SUM_X2]),
        diverged=diverged,
        history=history,
    )


__all__ = [
    "AVAILABLE",
    "SHIM_SLOTS",
    "LoopPlan",
    "LoopResult",
    "compiled_loop",
    "fmi3_shims",
    "function_address",
]
