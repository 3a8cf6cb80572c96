"""The compilation settings of robocrane's allocation-free kernels.

:func:`kernel` is ``numba.njit`` with the settings every hot-path kernel
shares: cached, NumPy's error model (no ``ZeroDivisionError`` checks) and
**without numba's reference-counting runtime** (NRT). With the runtime, every
array a kernel hands to an inlined helper gets an atomic increment/decrement
pair around its use that numba's pruning does not always remove; in the
simulated crane's board step those pairs cost ten times the arithmetic
(measured 100 ns against 12 ns per winch). Without it the kernels cannot
allocate at all — ``np.empty`` in one is a compile error — which is what the
control cycle and the plant's inner loop promise anyway. Kernels that
allocate (set-up, Python-facing wrappers) use plain ``njit``.

Two consequences of compiling without the runtime: a kernel cannot return an
array it made (a view of an argument included), so helpers that hand out views
are ``inline="always"``; and numba compiles a kernel's callees with its flags,
so everything a kernel calls must be allocation-free too. The control cycle's
kernels keep Python's error model (a division by zero raises, and the cycle
latches it as a fault); the plant's use NumPy's.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np
from numba import njit, typeof
from numba.core.errors import NumbaExperimentalFeatureWarning

# the QP's constraint blocks are a tuple of kernels unrolled at compile time
# (robocrane.control.core.qp.fill_rows): numba types them as function values and says
# so on every compilation of a caller
warnings.filterwarnings("ignore", message="First-class function type feature is experimental",
                        category=NumbaExperimentalFeatureWarning)

F = TypeVar("F", bound=Callable[..., Any])


def kernel(**options: Any) -> Callable[[F], F]:
    """``njit(cache=True, error_model="numpy", _nrt=False, **options)``."""
    settings: dict[str, Any] = {"cache": True, "error_model": "numpy", "_nrt": False}
    settings.update(options)
    return cast(Callable[[F], F], njit(**settings))


def entry_point(dispatcher: Any, *args: Any) -> Callable[..., Any]:
    """The compiled entry point of ``dispatcher`` for the types of ``args`` (loaded from
    numba's cache or compiled now).

    Calling it skips numba's per-call type dispatch (~0.3 µs on the target machine),
    but it converts its arguments to exactly those types without checking them: only
    for calls whose arguments always have them (buffers the caller owns, Python
    scalars, arrays checked once and known by identity); arrays of another dtype or
    layout would be misread.
    """
    return cast(Callable[..., Any], dispatcher.compile(tuple(typeof(a) for a in args)))


def exact_array(a: object, dtype: Any, shape: tuple[int, ...]) -> bool:
    """``a`` is a writeable C-contiguous ndarray of ``dtype`` and ``shape`` (``-1``: any
    size on that axis) — exactly the type an :func:`entry_point` compiled for such an
    array takes."""
    return (type(a) is np.ndarray and a.dtype == dtype and a.ndim == len(shape)
            and all(n == -1 or n == m for n, m in zip(shape, a.shape, strict=True))
            and a.flags.c_contiguous and a.flags.writeable)
