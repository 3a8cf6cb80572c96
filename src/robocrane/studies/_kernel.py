"""The batched pose evaluator's general compiled kernel (numba, cached on disk).

Any six attachment points. (Models with the seed's topology — attachment
points equal in pairs — go through the cheaper closed form of
:mod:`robocrane.studies._paired`, which hands its few hard poses back here.)

One pass per pose, straight-line and branch-free so that LLVM vectorises the
loop over poses (4 poses per AVX2 instruction): rotation from ``xyzrpy``
(branch-free sine/cosine), the six cable columns, the gravity right-hand side,
a 6×7 Gaussian elimination with partial pivoting written out as tuples in
registers (row exchanges become selects), back substitution and the checks.
Poses go through the kernel in chunks of :data:`CHUNK` laid out
structure-of-arrays in one scratch (one row per coordinate and per result
field); results leave as rows of one ``(N_FIELDS, N)`` block (:data:`FIELDS`).

Two choices make it cheaper than the single-pose path and change only rounding:

* the columns are left unnormalised, ``W' = W·diag(L)`` (no divisions), and the
  solution is scaled back, ``t = L·(W'⁻¹·(−w))``; row pivoting chooses the same
  pivots for ``W'`` as for ``W`` (a column scale does not change which entry of
  a column is largest);
* back substitution multiplies by the pivots' reciprocals.

Conditioning: ``|det W| = |det W'| / ΠL`` with ``|det W'|`` the product of the
pivots, and
with ``σ_max ≤ ‖W‖_F ≤ F = sqrt(6 + Σ|b_i|²)`` (since ``|u_i| = 1`` and
``|r_i × u_i| ≤ |b_i|``) the 2-norm condition number obeys
``cond(W) ≤ F⁶ / |det W|``: a cheap, certified upper bound. Poses whose bound
exceeds a screen are marked :data:`SUSPECT` and the caller decides them with
the exact condition number, as :func:`robocrane.statics.feasibility` does.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from robocrane.studies._trig import sincos

#: fields of the output block, in order
FIELDS = (
    "t0", "t1", "t2", "t3", "t4", "t5",
    "min_margin", "limiting_cable", "min_plane_distance", "max_tension", "cond_bound", "status",
)
F_TENSIONS = 0
F_MIN_MARGIN = 6
F_LIMITING = 7
F_PLANE = 8
F_MAX_TENSION = 9
F_COND_BOUND = 10
F_STATUS = 11
N_FIELDS = 12

#: status bits
SLACK = 1
OVERLOADED = 2
TOO_CLOSE = 4
SINGULAR = 8
SUSPECT = 16  # the cheap bound cannot exclude cond(W) > limit: the caller checks exactly
FALLBACK = 32  # the paired kernel met a small pivot: the caller re-runs the general kernel

#: layout of the constants vector
C_BASE = 0  # 18: exit points a_i (x, y, z) per cable
C_PLAT = 18  # 18: attachment points b_i in {P}
C_PLANE = 36  # 4: n (3), d
C_GRAV = 40  # 3: g [m/s²]
C_MASS = 43  # 1: total mass M [kg]
C_MOMENT = 44  # 3: first moment s = Σ m·c in {P} [kg·m]
C_WRENCH = 47  # 6: extra wrench (f, m) in {B} about the platform origin
C_TMIN = 53
C_TMAX = 54
C_DMIN = 55
C_BOUND = 56  # ‖W‖_F⁶ bound constant
C_SCREEN = 57  # cond bound above which a pose is SUSPECT
C_PAIRED = 58  # 1: attachment points pairwise equal (0=1, 2=3, 4=5), see _paired
C_NU = 59  # |ν| = |(b_E − b_D) × (b_F − b_D)| [m²] (paired geometry)
C_DET_T = 60  # |ν|⁴·|b_E − b_D|² (paired geometry)
N_CONSTS = 61

FMA = {"contract"}
"""Allow fused multiply-add (nothing else of fast-math: NaN and ∞ keep their meaning)."""
CHUNK = 256
"""Poses per chunk: the scratch (24 rows of 256 doubles, 48 KiB) stays in L1/L2."""
IN_ROWS = 12
"""Scratch rows: R (row-major) and p of each pose."""
TINY = 1e-14
"""Relative pivot size below which W counts as singular (as in ``_kernels.solve6``)."""


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _column(a, b, r, p, plane):  # pragma: no cover - compiled
    """Unnormalised column ``(ℓ, r×ℓ) = L·(u, r×u)`` of W for one cable, its length L
    and the attachment point's distance below the plane."""
    bx, by, bz = b
    rx = r[0] * bx + r[1] * by + r[2] * bz
    ry = r[3] * bx + r[4] * by + r[5] * bz
    rz = r[6] * bx + r[7] * by + r[8] * bz
    qx = p[0] + rx
    qy = p[1] + ry
    qz = p[2] + rz
    lx = a[0] - qx
    ly = a[1] - qy
    lz = a[2] - qz
    ln = math.sqrt(lx * lx + ly * ly + lz * lz)
    dist = plane[0] * qx + plane[1] * qy + plane[2] * qz - plane[3]
    return (lx, ly, lz, ry * lz - rz * ly, rz * lx - rx * lz, rx * ly - ry * lx), ln, dist


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _order(x, y):  # pragma: no cover - compiled
    """Put the row with the larger leading magnitude first (ties keep ``x``)."""
    s = abs(y[0]) > abs(x[0])
    return (y, x) if s else (x, y)


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _e7(p, r, inv):  # pragma: no cover - compiled
    f = r[0] * inv
    return (r[1] - f * p[1], r[2] - f * p[2], r[3] - f * p[3], r[4] - f * p[4],
            r[5] - f * p[5], r[6] - f * p[6])


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _e6(p, r, inv):  # pragma: no cover - compiled
    f = r[0] * inv
    return (r[1] - f * p[1], r[2] - f * p[2], r[3] - f * p[3], r[4] - f * p[4],
            r[5] - f * p[5])


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _e5(p, r, inv):  # pragma: no cover - compiled
    f = r[0] * inv
    return (r[1] - f * p[1], r[2] - f * p[2], r[3] - f * p[3], r[4] - f * p[4])


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _e4(p, r, inv):  # pragma: no cover - compiled
    f = r[0] * inv
    return (r[1] - f * p[1], r[2] - f * p[2], r[3] - f * p[3])


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _e3(p, r, inv):  # pragma: no cover - compiled
    f = r[0] * inv
    return (r[1] - f * p[1], r[2] - f * p[2])


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _solve(r0, r1, r2, r3, r4, r5):  # pragma: no cover - compiled
    """Solve the augmented 6×7 system by elimination with partial pivoting.

    Returns ``(x, pivots)``: the solution and the six pivots (their product is ±det).
    """
    # column 0
    r0, r1 = _order(r0, r1)
    r0, r2 = _order(r0, r2)
    r0, r3 = _order(r0, r3)
    r0, r4 = _order(r0, r4)
    r0, r5 = _order(r0, r5)
    i0 = 1.0 / r0[0]
    s1 = _e7(r0, r1, i0)
    s2 = _e7(r0, r2, i0)
    s3 = _e7(r0, r3, i0)
    s4 = _e7(r0, r4, i0)
    s5 = _e7(r0, r5, i0)
    # column 1
    s1, s2 = _order(s1, s2)
    s1, s3 = _order(s1, s3)
    s1, s4 = _order(s1, s4)
    s1, s5 = _order(s1, s5)
    i1 = 1.0 / s1[0]
    t2 = _e6(s1, s2, i1)
    t3 = _e6(s1, s3, i1)
    t4 = _e6(s1, s4, i1)
    t5 = _e6(s1, s5, i1)
    # column 2
    t2, t3 = _order(t2, t3)
    t2, t4 = _order(t2, t4)
    t2, t5 = _order(t2, t5)
    i2 = 1.0 / t2[0]
    v3 = _e5(t2, t3, i2)
    v4 = _e5(t2, t4, i2)
    v5 = _e5(t2, t5, i2)
    # column 3
    v3, v4 = _order(v3, v4)
    v3, v5 = _order(v3, v5)
    i3 = 1.0 / v3[0]
    w4 = _e4(v3, v4, i3)
    w5 = _e4(v3, v5, i3)
    # column 4
    w4, w5 = _order(w4, w5)
    i4 = 1.0 / w4[0]
    z5 = _e3(w4, w5, i4)
    i5 = 1.0 / z5[0]
    # back substitution with the pivots' reciprocals
    x5 = z5[1] * i5
    x4 = (w4[2] - w4[1] * x5) * i4
    x3 = (v3[3] - v3[1] * x4 - v3[2] * x5) * i3
    x2 = (t2[4] - t2[1] * x3 - t2[2] * x4 - t2[3] * x5) * i2
    x1 = (s1[5] - s1[1] * x2 - s1[2] * x3 - s1[3] * x4 - s1[4] * x5) * i1
    x0 = (r0[6] - r0[1] * x1 - r0[2] * x2 - r0[3] * x3 - r0[4] * x4 - r0[5] * x5) * i0
    return (x0, x1, x2, x3, x4, x5), (r0[0], s1[0], t2[0], v3[0], w4[0], z5[0])


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _first_min(m):  # pragma: no cover - compiled
    """Smallest entry of a 6-tuple and the index of its first occurrence (as a float)."""
    best, at = m[0], 0.0
    best, at = (m[1], 1.0) if m[1] < best else (best, at)
    best, at = (m[2], 2.0) if m[2] < best else (best, at)
    best, at = (m[3], 3.0) if m[3] < best else (best, at)
    best, at = (m[4], 4.0) if m[4] < best else (best, at)
    best, at = (m[5], 5.0) if m[5] < best else (best, at)
    return best, at


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _unpack(c):  # pragma: no cover - compiled
    """The constants vector as tuples (loop-invariant registers)."""
    a = ((c[0], c[1], c[2]), (c[3], c[4], c[5]), (c[6], c[7], c[8]),
         (c[9], c[10], c[11]), (c[12], c[13], c[14]), (c[15], c[16], c[17]))
    b = ((c[18], c[19], c[20]), (c[21], c[22], c[23]), (c[24], c[25], c[26]),
         (c[27], c[28], c[29]), (c[30], c[31], c[32]), (c[33], c[34], c[35]))
    plane = (c[36], c[37], c[38], c[39])
    load = (c[40], c[41], c[42], c[43], c[44], c[45], c[46],
            c[47], c[48], c[49], c[50], c[51], c[52])
    lim = (c[53], c[54], c[55], c[56], c[57])
    return a, b, plane, load, lim


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _evaluate_one(r, p, a, b, plane, load, lim):  # pragma: no cover - compiled
    """Evaluate the pose ``(r, p)`` (r: row-major 9-tuple); returns the :data:`FIELDS`."""
    w0, l0, d0 = _column(a[0], b[0], r, p, plane)
    w1, l1, d1 = _column(a[1], b[1], r, p, plane)
    w2, l2, d2 = _column(a[2], b[2], r, p, plane)
    w3, l3, d3 = _column(a[3], b[3], r, p, plane)
    w4, l4, d4 = _column(a[4], b[4], r, p, plane)
    w5, l5, d5 = _column(a[5], b[5], r, p, plane)
    # right-hand side −w_ext: f = M·g + f_x, m = (R·s) × g + m_x
    gx, gy, gz, mass, sx, sy, sz, fx, fy, fz, mx, my, mz = load
    cx = r[0] * sx + r[1] * sy + r[2] * sz
    cy = r[3] * sx + r[4] * sy + r[5] * sz
    cz = r[6] * sx + r[7] * sy + r[8] * sz
    rows = (
        (w0[0], w1[0], w2[0], w3[0], w4[0], w5[0], -(mass * gx + fx)),
        (w0[1], w1[1], w2[1], w3[1], w4[1], w5[1], -(mass * gy + fy)),
        (w0[2], w1[2], w2[2], w3[2], w4[2], w5[2], -(mass * gz + fz)),
        (w0[3], w1[3], w2[3], w3[3], w4[3], w5[3], -((cy * gz - cz * gy) + mx)),
        (w0[4], w1[4], w2[4], w3[4], w4[4], w5[4], -((cz * gx - cx * gz) + my)),
        (w0[5], w1[5], w2[5], w3[5], w4[5], w5[5], -((cx * gy - cy * gx) + mz)),
    )
    x, piv = _solve(rows[0], rows[1], rows[2], rows[3], rows[4], rows[5])
    # W = W'·diag(L): t = x·L, det W = det W' / ΠL; a pivot below 1e-14·L_c of its
    # column's scale marks W as (numerically) singular
    t = (x[0] * l0, x[1] * l1, x[2] * l2, x[3] * l3, x[4] * l4, x[5] * l5)
    regular = (
        abs(piv[0]) > TINY * l0 and abs(piv[1]) > TINY * l1 and abs(piv[2]) > TINY * l2
        and abs(piv[3]) > TINY * l3 and abs(piv[4]) > TINY * l4 and abs(piv[5]) > TINY * l5
    )
    det = abs(piv[0] * piv[1] * piv[2] * piv[3] * piv[4] * piv[5])
    lprod = l0 * l1 * l2 * l3 * l4 * l5
    t_min, t_max, d_min, bound, screen = lim
    # margins, the first smallest (as numpy's nanargmin), extremes, flags
    t0, t1, t2, t3, t4, t5 = t
    best, limiting = _first_min(
        (min(t0 - t_min, t_max - t0), min(t1 - t_min, t_max - t1), min(t2 - t_min, t_max - t2),
         min(t3 - t_min, t_max - t3), min(t4 - t_min, t_max - t4), min(t5 - t_min, t_max - t5))
    )
    t_lo = min(t0, t1, t2, t3, t4, t5)
    t_hi = max(t0, t1, t2, t3, t4, t5)
    dmin = min(d0, d1, d2, d3, d4, d5)
    cond_bound = bound * lprod / det if det > 0.0 else math.inf
    status = (
        (SLACK if t_lo < t_min else 0)
        + (OVERLOADED if t_hi > t_max else 0)
        + (TOO_CLOSE if dmin < d_min else 0)
        + (0 if regular else SINGULAR)
        + (SUSPECT if not regular or not cond_bound <= screen else 0)
    )
    nan = math.nan
    if not regular:
        t0 = t1 = t2 = t3 = t4 = t5 = t_hi = nan
        best = -math.inf
        limiting = 0.0
        cond_bound = math.inf
    return (t0, t1, t2, t3, t4, t5, best, limiting, dmin, t_hi, cond_bound, float(status))


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _core(buf, m, a, b, plane, load, lim):  # pragma: no cover - compiled
    """Evaluate the ``m`` poses of the scratch ``buf`` (rows 0–11: R row-major, then p;
    row stride CHUNK); field ``f`` of pose ``k`` goes to ``buf[(IN_ROWS + f)·CHUNK + k]``.

    Inputs and outputs share one scratch on purpose: LLVM then sees constant distances
    between every load and store and vectorises without runtime alias checks.
    """
    for k in range(m):
        r = (buf[k], buf[CHUNK + k], buf[2 * CHUNK + k],
             buf[3 * CHUNK + k], buf[4 * CHUNK + k], buf[5 * CHUNK + k],
             buf[6 * CHUNK + k], buf[7 * CHUNK + k], buf[8 * CHUNK + k])
        p = (buf[9 * CHUNK + k], buf[10 * CHUNK + k], buf[11 * CHUNK + k])
        v = _evaluate_one(r, p, a, b, plane, load, lim)
        o = IN_ROWS * CHUNK + k
        out = buf
        out[o] = v[0]
        out[o + CHUNK] = v[1]
        out[o + 2 * CHUNK] = v[2]
        out[o + 3 * CHUNK] = v[3]
        out[o + 4 * CHUNK] = v[4]
        out[o + 5 * CHUNK] = v[5]
        out[o + 6 * CHUNK] = v[6]
        out[o + 7 * CHUNK] = v[7]
        out[o + 8 * CHUNK] = v[8]
        out[o + 9 * CHUNK] = v[9]
        out[o + 10 * CHUNK] = v[10]
        out[o + 11 * CHUNK] = v[11]


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _flush(buf, m, out, start):  # pragma: no cover - compiled
    """Copy the fields of a chunk from the scratch to ``out[:, start:start + m]``."""
    for f in range(N_FIELDS):
        src = (IN_ROWS + f) * CHUNK
        for k in range(m):
            out[f, start + k] = buf[src + k]


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def fill_chunk(q, start, m, buf):  # pragma: no cover - compiled
    """Scratch rows 0–11 (R row-major, then p) for poses ``start … start+m`` of ``q``.

    ``q`` is ``(N, 6)`` xyzrpy (``R = Rz(φz)·Ry(φy)·Rx(φx)``, by the branch-free
    sine/cosine) or ``(N, 16)`` flattened 4×4 matrices.
    """
    if q.shape[1] == 16:
        for k in range(m):
            for i in range(3):
                for j in range(3):
                    buf[(3 * i + j) * CHUNK + k] = q[start + k, 4 * i + j]
                buf[(9 + i) * CHUNK + k] = q[start + k, 4 * i + 3]
        return
    for k in range(m):  # the coordinates go to the field rows, free until the core
        for e in range(6):
            buf[(IN_ROWS + e) * CHUNK + k] = q[start + k, e]
    for k in range(m):
        o = IN_ROWS * CHUNK + k
        sx, cx = sincos(buf[o + 3 * CHUNK])
        sy, cy = sincos(buf[o + 4 * CHUNK])
        sz, cz = sincos(buf[o + 5 * CHUNK])
        buf[k] = cz * cy
        buf[CHUNK + k] = cz * sy * sx - sz * cx
        buf[2 * CHUNK + k] = cz * sy * cx + sz * sx
        buf[3 * CHUNK + k] = sz * cy
        buf[4 * CHUNK + k] = sz * sy * sx + cz * cx
        buf[5 * CHUNK + k] = sz * sy * cx - cz * sx
        buf[6 * CHUNK + k] = -sy
        buf[7 * CHUNK + k] = cy * sx
        buf[8 * CHUNK + k] = cy * cx
        buf[9 * CHUNK + k] = buf[o]
        buf[10 * CHUNK + k] = buf[o + CHUNK]
        buf[11 * CHUNK + k] = buf[o + 2 * CHUNK]


@njit(cache=True, error_model="numpy", fastmath=FMA)
def evaluate_poses(q, c, out):  # pragma: no cover - compiled
    """Evaluate poses ``q`` — ``(N, 6)`` xyzrpy or ``(N, 16)`` flattened 4×4 — into
    ``out (N_FIELDS, N)`` (one row per field of :data:`FIELDS`); the constants ``c``
    follow the ``C_*`` layout."""
    a, b, plane, load, lim = _unpack(c)
    n = q.shape[0]
    buf = np.empty((IN_ROWS + N_FIELDS) * CHUNK)
    for start in range(0, n, CHUNK):
        m = min(CHUNK, n - start)
        fill_chunk(q, start, m, buf)
        _core(buf, m, a, b, plane, load, lim)
        _flush(buf, m, out, start)


@njit(cache=True, error_model="numpy", fastmath=FMA)
def lengths_poses(q, c, out):  # pragma: no cover - compiled
    """Cable lengths ``|a_i − (p + R·b_i)|`` [m] of poses ``q`` (as for
    :func:`evaluate_poses`) into ``out (N, 6)``."""
    a, b, plane, _, _ = _unpack(c)
    n = q.shape[0]
    buf = np.empty((IN_ROWS + N_FIELDS) * CHUNK)
    for start in range(0, n, CHUNK):
        m = min(CHUNK, n - start)
        fill_chunk(q, start, m, buf)
        for k in range(m):
            r = (buf[k], buf[CHUNK + k], buf[2 * CHUNK + k],
                 buf[3 * CHUNK + k], buf[4 * CHUNK + k], buf[5 * CHUNK + k],
                 buf[6 * CHUNK + k], buf[7 * CHUNK + k], buf[8 * CHUNK + k])
            p = (buf[9 * CHUNK + k], buf[10 * CHUNK + k], buf[11 * CHUNK + k])
            for i in range(6):
                _, ln, _ = _column(a[i], b[i], r, p, plane)
                out[start + k, i] = ln
