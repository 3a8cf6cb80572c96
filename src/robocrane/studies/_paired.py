"""Closed-form tensions for the seed's cable topology (compiled, vectorised).

When the six attachment points coincide in pairs — D carries cables 1 and 2,
E cables 3 and 4, F cables 5 and 6 (the seed's eq. 7, and every model built
from ``a, b, h`` and exit offsets) — the 6×6 system ``W'·s = −w`` splits.
With moments about D, ``e = r_E − r_D``, ``g = r_F − r_D``, ``ν = e × g`` (the
platform normal), ``w = ν × e``, ``h = ν × g`` and the vertex forces
``P_V = Σ s_i ℓ_i`` over the two cables of V, the equations

* ``ν·P_D = ν·F + (g − e)·M_D``, ``ν·P_E = −g·M_D``, ``ν·P_F = e·M_D``
  (one equation per vertex, in its two tensions),
* ``e·ΣP = e·F``, ``w·ΣP = w·F`` (in-plane force balance),
* ``w·P_E + h·P_F = ν·M_D`` (moment about the platform normal),

with ``F = −f``, ``M_D = −m − r_D × F``, are ``T·(W'·s + w) = 0`` for a
matrix T with ``|det T| = |ν|⁴·|e|²`` (constant for a rigid platform). Each
vertex equation is solved for the cable with the larger normal component (a
two-way pivot), the rest is a 3×3 system solved with partial pivoting: about
two thirds of the instructions of the general elimination, no 6-row pivot searches.

A vertex pivot smaller than :data:`TAU`·|ν|·L (a pair of cables nearly in the
platform plane, where this order of elimination could lose digits) marks the
pose :data:`~robocrane.studies._kernel.FALLBACK`; the caller re-evaluates
those poses with the general kernel. Outputs and status bits are those of
:mod:`robocrane.studies._kernel`.

The kernels inline helpers of ``_kernel.py`` and ``_trig.py``; numba's on-disk
cache is keyed by a stamp of all of them (:mod:`robocrane._numba_cache`), so an
edit of either is seen without clearing anything.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from robocrane.studies._kernel import (
    C_DET_T,
    C_NU,
    CHUNK,
    FALLBACK,
    FMA,
    IN_ROWS,
    N_FIELDS,
    OVERLOADED,
    SINGULAR,
    SLACK,
    SUSPECT,
    TOO_CLOSE,
    _first_min,
    _flush,
    _order,
    _unpack,
    fill_chunk,
)

TAU = 0.05
"""Smallest accepted |vertex pivot| / (|ν|·L): bounds the growth of this elimination."""


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _rot(r, b):  # pragma: no cover - compiled
    bx, by, bz = b
    return (r[0] * bx + r[1] * by + r[2] * bz, r[3] * bx + r[4] * by + r[5] * bz,
            r[6] * bx + r[7] * by + r[8] * bz)


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _dot(x, y):  # pragma: no cover - compiled
    return x[0] * y[0] + x[1] * y[1] + x[2] * y[2]


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _cross(x, y):  # pragma: no cover - compiled
    return (x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0])


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _cable(a, q, nu, e, w, h):  # pragma: no cover - compiled
    """Length of ``ℓ = a − q`` and its components along ν, e, w and h."""
    lx = a[0] - q[0]
    ly = a[1] - q[1]
    lz = a[2] - q[2]
    ell = (lx, ly, lz)
    return (math.sqrt(lx * lx + ly * ly + lz * lz), _dot(nu, ell), _dot(e, ell), _dot(w, ell),
            _dot(h, ell))


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _vertex(na, nb, la, lb, beta, tol):  # pragma: no cover - compiled
    """Two-way pivot of one vertex equation ``na·s_a + nb·s_b = beta``.

    Returns (swap, pivot, m_o = other/pivot, m_b = beta/pivot, pivot too small).
    """
    swap = abs(nb) > abs(na)
    piv = nb if swap else na
    oth = na if swap else nb
    k = 1.0 / piv
    return swap, piv, oth * k, beta * k, abs(piv) < tol * (lb if swap else la)


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _paired_one(r, p, a, b, plane, load, lim, nu_norm, det_t):  # pragma: no cover - compiled
    """Evaluate one pose; returns the :data:`~robocrane.studies._kernel.FIELDS`."""
    r_d = _rot(r, b[0])
    r_e = _rot(r, b[2])
    r_f = _rot(r, b[4])
    q_d = (p[0] + r_d[0], p[1] + r_d[1], p[2] + r_d[2])
    q_e = (p[0] + r_e[0], p[1] + r_e[1], p[2] + r_e[2])
    q_f = (p[0] + r_f[0], p[1] + r_f[1], p[2] + r_f[2])
    e = (r_e[0] - r_d[0], r_e[1] - r_d[1], r_e[2] - r_d[2])
    g = (r_f[0] - r_d[0], r_f[1] - r_d[1], r_f[2] - r_d[2])
    nu = _cross(e, g)
    w = _cross(nu, e)
    h = _cross(nu, g)
    # per cable: length, and ℓ along ν (vertex rows), e and w (force rows), h (moment row)
    n0, v0, e0, w0, _ = _cable(a[0], q_d, nu, e, w, h)
    n1, v1, e1, w1, _ = _cable(a[1], q_d, nu, e, w, h)
    n2, v2, e2, w2, _ = _cable(a[2], q_e, nu, e, w, h)
    n3, v3, e3, w3, _ = _cable(a[3], q_e, nu, e, w, h)
    n4, v4, e4, w4, h4 = _cable(a[4], q_f, nu, e, w, h)
    n5, v5, e5, w5, h5 = _cable(a[5], q_f, nu, e, w, h)
    # right-hand side: F = −(M·g + f_x), M = −((R·s) × g + m_x), M_D = M − r_D × F
    gx, gy, gz, mass, sx, sy, sz, fx, fy, fz, mx, my, mz = load
    c = _rot(r, (sx, sy, sz))
    grav = (gx, gy, gz)
    mg = _cross(c, grav)
    big_f = (-(mass * gx + fx), -(mass * gy + fy), -(mass * gz + fz))
    rxf = _cross(r_d, big_f)
    m_d = (-(mg[0] + mx) - rxf[0], -(mg[1] + my) - rxf[1], -(mg[2] + mz) - rxf[2])
    e_md = _dot(e, m_d)
    g_md = _dot(g, m_d)
    # vertex equations, two-way pivots
    tol = TAU * nu_norm
    s_d, p_d, mo_d, mb_d, small_d = _vertex(v0, v1, n0, n1, _dot(nu, big_f) + g_md - e_md, tol)
    s_e, p_e, mo_e, mb_e, small_e = _vertex(v2, v3, n2, n3, -g_md, tol)
    s_f, p_f, mo_f, mb_f, small_f = _vertex(v4, v5, n4, n5, e_md, tol)
    # substitute the pivot cables into the in-plane force and normal moment rows
    ep_d, eo_d = (e1, e0) if s_d else (e0, e1)
    wp_d, wo_d = (w1, w0) if s_d else (w0, w1)
    ep_e, eo_e = (e3, e2) if s_e else (e2, e3)
    wp_e, wo_e = (w3, w2) if s_e else (w2, w3)
    ep_f, eo_f = (e5, e4) if s_f else (e4, e5)
    wp_f, wo_f = (w5, w4) if s_f else (w4, w5)
    hp_f, ho_f = (h5, h4) if s_f else (h4, h5)
    row4 = (eo_d - ep_d * mo_d, eo_e - ep_e * mo_e, eo_f - ep_f * mo_f,
            _dot(e, big_f) - ep_d * mb_d - ep_e * mb_e - ep_f * mb_f)
    row5 = (wo_d - wp_d * mo_d, wo_e - wp_e * mo_e, wo_f - wp_f * mo_f,
            _dot(w, big_f) - wp_d * mb_d - wp_e * mb_e - wp_f * mb_f)
    row6 = (wo_e - wp_e * mo_e, ho_f - hp_f * mo_f,
            _dot(nu, m_d) - wp_e * mb_e - hp_f * mb_f)
    # 3×3 with partial pivoting (row6 has no D term)
    row4, row5 = _order(row4, row5)
    i0 = 1.0 / row4[0]
    f = row5[0] * i0
    row5b = (row5[1] - f * row4[1], row5[2] - f * row4[2], row5[3] - f * row4[3])
    row5b, row6 = _order(row5b, row6)
    i1 = 1.0 / row5b[0]
    f = row6[0] * i1
    row6b = (row6[1] - f * row5b[1], row6[2] - f * row5b[2])
    i2 = 1.0 / row6b[0]
    y_f = row6b[1] * i2
    y_e = (row5b[2] - row5b[1] * y_f) * i1
    y_d = (row4[3] - row4[1] * y_e - row4[2] * y_f) * i0
    x_d = mb_d - mo_d * y_d
    x_e = mb_e - mo_e * y_e
    x_f = mb_f - mo_f * y_f
    t0 = (y_d if s_d else x_d) * n0
    t1 = (x_d if s_d else y_d) * n1
    t2 = (y_e if s_e else x_e) * n2
    t3 = (x_e if s_e else y_e) * n3
    t4 = (y_f if s_f else x_f) * n4
    t5 = (x_f if s_f else y_f) * n5
    det = abs(p_d * p_e * p_f * row4[0] * row5b[0] * row6b[0])
    lprod = n0 * n1 * n2 * n3 * n4 * n5
    t_min, t_max, d_min, bound, screen = lim
    best, limiting = _first_min(
        (min(t0 - t_min, t_max - t0), min(t1 - t_min, t_max - t1), min(t2 - t_min, t_max - t2),
         min(t3 - t_min, t_max - t3), min(t4 - t_min, t_max - t4), min(t5 - t_min, t_max - t5))
    )
    t_lo = min(t0, t1, t2, t3, t4, t5)
    t_hi = max(t0, t1, t2, t3, t4, t5)
    dmin = min(_dot(plane, q_d), _dot(plane, q_e), _dot(plane, q_f)) - plane[3]
    cond_bound = bound * lprod * det_t / det if det > 0.0 else math.inf
    regular = det > 0.0 and cond_bound < math.inf
    small = small_d or small_e or small_f
    status = (
        (SLACK if t_lo < t_min else 0)
        + (OVERLOADED if t_hi > t_max else 0)
        + (TOO_CLOSE if dmin < d_min else 0)
        + (0 if regular else SINGULAR)
        + (SUSPECT if not regular or not cond_bound <= screen else 0)
        + (FALLBACK if small else 0)
    )
    if not regular:
        nan = math.nan
        t0 = t1 = t2 = t3 = t4 = t5 = t_hi = nan
        best = -math.inf
        limiting = 0.0
        cond_bound = math.inf
    return (t0, t1, t2, t3, t4, t5, best, limiting, dmin, t_hi, cond_bound, float(status))


@njit(cache=True, error_model="numpy", fastmath=FMA, inline="always")
def _paired_core(buf, m, a, b, plane, load, lim, nu_norm, det_t):  # pragma: no cover
    """As :func:`robocrane.studies._kernel._core`, with the closed form."""
    for k in range(m):
        r = (buf[k], buf[CHUNK + k], buf[2 * CHUNK + k],
             buf[3 * CHUNK + k], buf[4 * CHUNK + k], buf[5 * CHUNK + k],
             buf[6 * CHUNK + k], buf[7 * CHUNK + k], buf[8 * CHUNK + k])
        p = (buf[9 * CHUNK + k], buf[10 * CHUNK + k], buf[11 * CHUNK + k])
        v = _paired_one(r, p, a, b, plane, load, lim, nu_norm, det_t)
        o = IN_ROWS * CHUNK + k
        buf[o] = v[0]
        buf[o + CHUNK] = v[1]
        buf[o + 2 * CHUNK] = v[2]
        buf[o + 3 * CHUNK] = v[3]
        buf[o + 4 * CHUNK] = v[4]
        buf[o + 5 * CHUNK] = v[5]
        buf[o + 6 * CHUNK] = v[6]
        buf[o + 7 * CHUNK] = v[7]
        buf[o + 8 * CHUNK] = v[8]
        buf[o + 9 * CHUNK] = v[9]
        buf[o + 10 * CHUNK] = v[10]
        buf[o + 11 * CHUNK] = v[11]


@njit(cache=True, error_model="numpy", fastmath=FMA)
def paired_poses(q, c, out):  # pragma: no cover - compiled
    """As :func:`robocrane.studies._kernel.evaluate_poses`, paired geometry only."""
    a, b, plane, load, lim = _unpack(c)
    nu_norm = c[C_NU]
    det_t = c[C_DET_T]
    n = q.shape[0]
    buf = np.empty((IN_ROWS + N_FIELDS) * CHUNK)
    for start in range(0, n, CHUNK):
        m = min(CHUNK, n - start)
        fill_chunk(q, start, m, buf)
        _paired_core(buf, m, a, b, plane, load, lim, nu_norm, det_t)
        _flush(buf, m, out, start)
