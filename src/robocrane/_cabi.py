"""Raw addresses in one place: C functions called by address from compiled code, the
addresses themselves, and typed pointers to buffers by address.

This is the only module that finds or calls anything by address (DESIGN §7); each
such call has a fallback on public APIs that the default test suite runs.

**MuJoCo's step** — :func:`robocrane.sim.kernel.run_native` runs batches of physics
steps without returning to Python by calling ``mj_step1``/``mj_step2`` through
:func:`call_void2`. It needs

* the functions' addresses in the shared library the bindings themselves loaded
  (found next to ``mujoco/__init__.py``; loading it again by path returns the same
  instance): :func:`mujoco_steppers`;
* the raw ``mjModel*``/``mjData*`` of the bindings' objects, which MuJoCo exposes only
  as the private ``MjModel._address``/``MjData._address``: :func:`mujoco_structs`.

When either is missing, or the platform's calling convention is not one where a
64-bit integer passes exactly like a pointer (x86-64, AArch64), the plant falls back
to a Python loop over the public ``mujoco.mj_step1``/``mj_step2`` with the same
compiled :func:`~robocrane.sim.kernel.substep` between them — the same arithmetic in
the same order, so the same trajectory bit for bit (``tests/sim/test_native_fallback.py``
holds them together), only slower. The fallback can be forced with
``SimOptions(native=False)`` or the environment variable :data:`NATIVE_ENV`
(``ROBOCRANE_SIM_NATIVE=0``; ``=1`` insists on native stepping and fails where it is
not available).

**Addresses are data, never constants.** A kernel takes a function's address as an
int64 argument or reads it from a buffer: numba's on-disk cache would keep an address
that is only valid in the process that compiled it.

**Pointers to buffers** — the servo boards' handlers (:mod:`robocrane.sim.boards`) and
the plant's loop find the plant's arrays through one vector of their addresses (NumPy's
public ``ndarray.ctypes.data``), so a call from Python passes two arguments instead of
a dozen; the pointer intrinsics below turn such an int64 into a typed pointer for
``numba.carray``. They call nothing.
"""

from __future__ import annotations

import ctypes
import functools
import os
import platform
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from llvmlite import ir
from numba import types
from numba.extending import intrinsic

NATIVE_ENV = "ROBOCRANE_SIM_NATIVE"
"""Environment variable: ``0`` forces the plant's public-API stepping, ``1`` requires
native stepping (unset: native where available)."""

_LIBRARY_PATTERNS = ("libmujoco.so*", "libmujoco*.dylib", "mujoco*.dll")
_SUPPORTED_MACHINES = {"x86_64", "amd64", "aarch64", "arm64"}


# -- calling C by address (compile time: numba intrinsics) --------------------------------
def _call_void2_typer(typingctx, fn, a, b):  # pragma: no cover - compile time
    """Call the C function at address ``fn`` as ``void f(int64, int64)``."""
    sig = types.void(types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        fnty = ir.FunctionType(ir.VoidType(), [ir.IntType(64), ir.IntType(64)])
        builder.call(builder.inttoptr(args[0], fnty.as_pointer()), [args[1], args[2]])
        return context.get_dummy_value()

    return sig, codegen


call_void2: Any = intrinsic(_call_void2_typer)
"""``call_void2(fn, a, b)``: the C function at ``fn`` as ``void f(int64, int64)``."""


# -- typed pointers to buffers by address ------------------------------------------------------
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


# -- MuJoCo's entry points and structs ---------------------------------------------------------
def native_requested(environ: Mapping[str, str] | None = None) -> bool | None:
    """What :data:`NATIVE_ENV` asks for: False (``0``/``false``/``no``/``off``), True
    (``1``/``true``/``yes``/``on``) or None (unset, empty or anything else)."""
    value = (os.environ if environ is None else environ).get(NATIVE_ENV, "").strip().lower()
    if value in ("0", "false", "no", "off"):
        return False
    if value in ("1", "true", "yes", "on"):
        return True
    return None


def _mujoco_library() -> Path | None:
    import mujoco

    here = Path(mujoco.__file__).resolve().parent
    for pattern in _LIBRARY_PATTERNS:
        hits = sorted(here.glob(pattern))
        if hits:
            return hits[-1]
    return None


@functools.cache
def mujoco_steppers() -> tuple[int, int] | None:
    """Addresses of ``mj_step1`` and ``mj_step2`` in the bindings' library, or None
    where native stepping cannot work here (then the plant uses the public API)."""
    import mujoco

    if platform.machine().lower() not in _SUPPORTED_MACHINES:
        return None
    if not hasattr(mujoco.MjModel, "_address") or not hasattr(mujoco.MjData, "_address"):
        return None
    path = _mujoco_library()
    if path is None:
        return None
    try:
        lib = ctypes.CDLL(str(path))
        fns = (lib.mj_step1, lib.mj_step2)
    except (OSError, AttributeError):
        return None
    addr = tuple(ctypes.cast(f, ctypes.c_void_p).value for f in fns)
    if addr[0] is None or addr[1] is None:
        return None
    return int(addr[0]), int(addr[1])


def mujoco_structs(model: Any, data: Any) -> tuple[int, int]:
    """The raw ``mjModel*`` and ``mjData*`` of the bindings' objects (only where
    :func:`mujoco_steppers` is not None, which checks that they exist)."""
    return int(model._address), int(data._address)
