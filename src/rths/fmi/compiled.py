"""Calling FMI C functions by address from numba-compiled code.

The step loop (:mod:`rths.fmi.steploop`) compiled by numba receives each
FMU's ``fmi2SetReal``/``fmi2DoStep``/``fmi2GetReal`` as raw function
addresses (read from the loaded library), the component pointers, the
value-reference arrays and the master's shared value buffer, and calls them
through the intrinsics here (:func:`_fmi2_real`, :func:`_fmi2_do_step`: an
``inttoptr`` to the FMI 2.0 prototype and an indirect call: no ctypes, no
per-FMU compilation, the compiled code is cached on disk). fmpy still loads,
instantiates, validates and initialises the FMUs
(:meth:`~rths.fmi.master.CosimSystem.configure`).

FMI 3.0
-------
An FMI 3.0 instance hands the loop three numba ``cfunc`` shims with the FMI
2.0 signatures (:func:`fmi3_shims`) and, as its "component", the address of
a small block (:data:`SHIM_SLOTS` int64: the fmi3Instance, the addresses of
its ``fmi3SetFloat64``, ``fmi3GetFloat64``, ``fmi3DoStep``, and scratch
space for fmi3DoStep's out-arguments). The shims call the FMI 3.0 functions
(nValues = nValueReferences: scalars only; noSetFMUStatePriorToCurrentPoint
true) and turn a step that sets terminateSimulation or earlyReturn into the
status :data:`rths.fmi.status.STEP_ENDED` (+1 for earlyReturn). The
compiled step and its interpreted twin (through ctypes) then call the same C code.

The GIL
-------
The compiled step runs holding the GIL (numba's default), like its
interpreted twin calling through :class:`ctypes.PyDLL`: pythonfmu's FMUs take the GIL inside every
call with ``PyGILState_Ensure``, which is reentrant, and the FMUs' Python
code may still let other threads run between bytecodes as usual.
"""

from __future__ import annotations

import ctypes

try:  # numba is a dependency of rths, but the FMU engine does not need it
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    AVAILABLE = True
except ImportError:  # pragma: no cover - numba is installed with rths
    AVAILABLE = False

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

    from .status import STEP_ENDED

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


__all__ = [
    "AVAILABLE",
    "SHIM_SLOTS",
    "fmi3_shims",
    "function_address",
]
