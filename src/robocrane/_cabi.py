"""Compiled code calling C by address: numba intrinsics shared by the kernels.

A kernel that calls a C function (MuJoCo's step, the native ruckig shim, the
C library's clock) takes the function's address as an int64 argument or
reads it from a buffer, never as a compile-time constant: numba's on-disk
cache would keep an address that is only valid in the process that compiled
it. The pointer intrinsics turn an int64 address into a typed pointer (for
``numba.carray``).
"""

from __future__ import annotations

from typing import Any

from llvmlite import ir
from numba import types
from numba.extending import intrinsic


def _call_void2_typer(typingctx, fn, a, b):  # pragma: no cover - compile time
    """Call the C function at address ``fn`` as ``void f(int64, int64)``."""
    sig = types.void(types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [ir.IntType(64), ir.IntType(64)])
        builder.call(builder.inttoptr(args[0], fnty.as_pointer()), [args[1], args[2]])
        return context.get_dummy_value()

    return sig, codegen


call_void2: Any = intrinsic(_call_void2_typer)


def _call_i32_typer(n_args: int) -> Any:  # pragma: no cover - compile time
    """The typer of an intrinsic calling ``int32 f(int64 × n_args)`` at an address."""
    def typer(typingctx, fn, *args):
        sig = types.int32(*([types.int64] * (n_args + 1)))

        def codegen(context, builder, signature, llargs):
            fnty = ir.FunctionType(ir.IntType(32), [ir.IntType(64)] * n_args)
            return builder.call(builder.inttoptr(llargs[0], fnty.as_pointer()), list(llargs[1:]))

        return sig, codegen

    return typer


def _typer_1(typingctx, fn, a):  # pragma: no cover - compile time
    return _call_i32_typer(1)(typingctx, fn, a)


def _typer_2(typingctx, fn, a, b):  # pragma: no cover - compile time
    return _call_i32_typer(2)(typingctx, fn, a, b)


call_i32_1: Any = intrinsic(_typer_1)
"""``call_i32_1(fn, a)``: the C function at ``fn`` as ``int32 f(int64)``."""
call_i32_2: Any = intrinsic(_typer_2)
"""``call_i32_2(fn, a, b)``: the C function at ``fn`` as ``int32 f(int64, int64)``."""


def _pointer_intrinsic(element: Any) -> Any:  # pragma: no cover - compile time
    """An intrinsic taking an int64 address to a pointer to ``element``."""
    def typer(typingctx, addr):
        sig = types.CPointer(element)(types.int64)

        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

        return sig, codegen

    return intrinsic(typer)


f64_pointer: Any = _pointer_intrinsic(types.float64)
i64_pointer: Any = _pointer_intrinsic(types.int64)
u8_pointer: Any = _pointer_intrinsic(types.uint8)
i8_pointer: Any = _pointer_intrinsic(types.int8)
i32_pointer: Any = _pointer_intrinsic(types.int32)


def perf_counter_clock() -> tuple[int, int] | None:
    """``(address of clock_gettime, clock id)`` of the clock behind
    :func:`time.perf_counter`, for kernels that time themselves on its scale; None
    where that clock is not ``clock_gettime(CLOCK_MONOTONIC)`` or the C library does
    not export it."""
    import ctypes
    import time

    if time.get_clock_info("perf_counter").implementation != "clock_gettime(CLOCK_MONOTONIC)":
        return None
    try:
        fn = ctypes.CDLL(None).clock_gettime
    except (OSError, AttributeError):
        return None
    addr = ctypes.cast(fn, ctypes.c_void_p).value
    return None if addr is None else (int(addr), int(time.CLOCK_MONOTONIC))
