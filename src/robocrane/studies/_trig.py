"""Branch-free sine and cosine that LLVM can vectorise (numba has no SVML here).

``math.sin``/``math.cos`` compile to calls into the C library, and one call in a
loop stops LLVM from vectorising the whole loop. These kernels use the
fdlibm polynomials on ``[-π/4, π/4]`` after a two-constant Cody–Waite
reduction by π/2, with the quadrant chosen by selects, so a loop that calls
them stays a straight-line SIMD loop. Accuracy: within 2 ulp of the C library
for ``|x| < 1e5`` rad (tested), far beyond what poses need.
"""

from __future__ import annotations

import math

from numba import njit

_TWO_OVER_PI = 0.63661977236758134308
_PIO2_HI = 1.57079632673412561417e00  # first 33 bits of π/2
_PIO2_LO = 6.07710050650619224932e-11  # π/2 − _PIO2_HI

_S1 = -1.66666666666666324348e-01
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10

_C1 = 4.16666666666666019037e-02
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11


@njit(cache=True, error_model="numpy", inline="always")
def sincos(x: float) -> tuple[float, float]:  # pragma: no cover - compiled
    """``(sin x, cos x)`` without branches or library calls [rad]."""
    k = math.floor(x * _TWO_OVER_PI + 0.5)
    r = (x - k * _PIO2_HI) - k * _PIO2_LO
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    c = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    q = int(k)
    odd = (q & 1) != 0
    sin_x = c if odd else s
    cos_x = s if odd else c
    sin_x = -sin_x if (q & 2) != 0 else sin_x
    cos_x = -cos_x if ((q + 1) & 2) != 0 else cos_x
    return sin_x, cos_x
