"""MuJoCo's C entry points for the compiled stepping loop.

:func:`robocrane.sim.kernel.run_native` calls ``mj_step1``/``mj_step2`` from
numba by address, so a batch of physics steps never returns to Python. This
needs the shared library the Python bindings themselves loaded (found next to
``mujoco/__init__.py``; loading it again by path returns the same instance)
and the raw ``mjModel*``/``mjData*`` addresses (``MjModel._address``). When
either is missing, :func:`native_steppers` returns None and the plant falls
back to a Python loop over ``mujoco.mj_step1``/``mj_step2`` with the same
compiled :func:`~robocrane.sim.kernel.substep` (same results, slower).

Pointers are passed as 64-bit integers, which the x86-64 and AArch64 calling
conventions pass exactly like pointers.
"""

from __future__ import annotations

import ctypes
import functools
import platform
from pathlib import Path
from typing import Any

import mujoco

_PATTERNS = ("libmujoco.so*", "libmujoco*.dylib", "mujoco*.dll")
_SUPPORTED_MACHINES = {"x86_64", "amd64", "aarch64", "arm64"}


def _library_path() -> Path | None:
    here = Path(mujoco.__file__).resolve().parent
    for pattern in _PATTERNS:
        hits = sorted(here.glob(pattern))
        if hits:
            return hits[-1]
    return None


@functools.cache
def native_steppers() -> tuple[int, int] | None:
    """Addresses of ``mj_step1`` and ``mj_step2`` in the bindings' library, or None."""
    if platform.machine().lower() not in _SUPPORTED_MACHINES:
        return None
    if not hasattr(mujoco.MjModel, "_address") or not hasattr(mujoco.MjData, "_address"):
        return None
    path = _library_path()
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


def addresses(model: Any, data: Any) -> tuple[int, int]:
    """The raw ``mjModel*`` and ``mjData*`` addresses."""
    return int(model._address), int(data._address)
