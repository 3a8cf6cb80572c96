"""Compiled numerical kernels of the six-leg mechanism (numba, cached on disk).

These are the inner loops of inverse kinematics, the structure matrix, the
6×6 solve and the damped Newton forward kinematics. They take and fill
preallocated arrays and never raise: a status code reports failure. The
public, validated entry points are in :mod:`robocrane.kinematics`.

Notation (README "Conventions"): exit points ``a_i`` in {B}, attachment points
``b_i`` in {P}, ``r_i = R·b_i``, ``ℓ_i = a_i − (p + r_i)``, ``u_i = ℓ_i/|ℓ_i|``,
structure matrix column ``W[:, i] = (u_i, r_i × u_i)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from robocrane._jit import kernel

FK_OK = 0
FK_MAX_ITER = 1
FK_SINGULAR = 2
FK_NOT_FINITE = 3
FK_WORKSPACE = 238


@kernel(error_model="python", fastmath=False)
def lengths_batch(poses, a, b, out):  # pragma: no cover - compiled
    """Cable lengths for ``poses (N,4,4)`` into ``out (N,6)`` [m]."""
    n = poses.shape[0]
    for k in range(n):
        r00 = poses[k, 0, 0]
        r01 = poses[k, 0, 1]
        r02 = poses[k, 0, 2]
        r10 = poses[k, 1, 0]
        r11 = poses[k, 1, 1]
        r12 = poses[k, 1, 2]
        r20 = poses[k, 2, 0]
        r21 = poses[k, 2, 1]
        r22 = poses[k, 2, 2]
        px = poses[k, 0, 3]
        py = poses[k, 1, 3]
        pz = poses[k, 2, 3]
        for i in range(6):
            bx = b[i, 0]
            by = b[i, 1]
            bz = b[i, 2]
            lx = a[i, 0] - (px + r00 * bx + r01 * by + r02 * bz)
            ly = a[i, 1] - (py + r10 * bx + r11 * by + r12 * bz)
            lz = a[i, 2] - (pz + r20 * bx + r21 * by + r22 * bz)
            out[k, i] = math.sqrt(lx * lx + ly * ly + lz * lz)


@kernel(error_model="python")
def structure_into(pose, a, b, w, lengths):  # pragma: no cover - compiled
    """Fill ``w (6,6)`` with W at ``pose`` and ``lengths (6,)``; return min length."""
    lmin = np.inf
    for i in range(6):
        bx = b[i, 0]
        by = b[i, 1]
        bz = b[i, 2]
        rx = pose[0, 0] * bx + pose[0, 1] * by + pose[0, 2] * bz
        ry = pose[1, 0] * bx + pose[1, 1] * by + pose[1, 2] * bz
        rz = pose[2, 0] * bx + pose[2, 1] * by + pose[2, 2] * bz
        lx = a[i, 0] - (pose[0, 3] + rx)
        ly = a[i, 1] - (pose[1, 3] + ry)
        lz = a[i, 2] - (pose[2, 3] + rz)
        ln = math.sqrt(lx * lx + ly * ly + lz * lz)
        lengths[i] = ln
        if ln < lmin:
            lmin = ln
        inv = 1.0 / ln if ln > 0.0 else 0.0
        ux = lx * inv
        uy = ly * inv
        uz = lz * inv
        w[0, i] = ux
        w[1, i] = uy
        w[2, i] = uz
        w[3, i] = ry * uz - rz * uy
        w[4, i] = rz * ux - rx * uz
        w[5, i] = rx * uy - ry * ux
    return lmin


@njit(cache=True)  # (allocates: not for the cycle)
def structure_batch(poses, a, b, out):  # pragma: no cover - compiled
    """W for each pose of ``poses (N,4,4)`` into ``out (N,6,6)``."""
    lengths = np.empty(6)
    for k in range(poses.shape[0]):
        structure_into(poses[k], a, b, out[k], lengths)


@kernel(error_model="python")
def solve6(m, rhs, x, work):  # pragma: no cover - compiled
    """Solve ``m·x = rhs`` (6×6) by Gaussian elimination with partial pivoting.

    ``m`` and ``rhs`` are left untouched (copied into ``work (6,7)``).
    Returns False when a pivot is below ``1e-14·max|m|`` (singular).
    """
    scale = 0.0
    for i in range(6):
        for j in range(6):
            v = m[i, j]
            work[i, j] = v
            if abs(v) > scale:
                scale = abs(v)
        work[i, 6] = rhs[i]
    if not scale > 0.0:
        return False
    tiny = 1e-14 * scale
    for c in range(6):
        piv = c
        best = abs(work[c, c])
        for r in range(c + 1, 6):
            if abs(work[r, c]) > best:
                best = abs(work[r, c])
                piv = r
        if not best > tiny:
            return False
        if piv != c:
            for j in range(c, 7):
                tmp = work[c, j]
                work[c, j] = work[piv, j]
                work[piv, j] = tmp
        inv = 1.0 / work[c, c]
        for r in range(c + 1, 6):
            f = work[r, c] * inv
            if f != 0.0:
                for j in range(c + 1, 7):
                    work[r, j] -= f * work[c, j]
    for i in range(5, -1, -1):
        s = work[i, 6]
        for j in range(i + 1, 6):
            s -= work[i, j] * x[j]
        x[i] = s / work[i, i]
    return True


@kernel(error_model="python")
def _residual(pose, a, b, target, w, lengths, res):  # pragma: no cover - compiled
    structure_into(pose, a, b, w, lengths)
    worst = 0.0
    sq = 0.0
    for i in range(6):
        e = lengths[i] - target[i]
        res[i] = e
        sq += e * e
        if abs(e) > worst:
            worst = abs(e)
    if not math.isfinite(sq):
        return np.inf, np.inf
    return worst, sq


@kernel(error_model="python")
def _apply_step(pose, step, alpha, out):  # pragma: no cover - compiled
    """``out = (p + α·v, exp(α·[ω])·R)`` for ``step = (v, ω)``."""
    wx = alpha * step[3]
    wy = alpha * step[4]
    wz = alpha * step[5]
    th2 = wx * wx + wy * wy + wz * wz
    th = math.sqrt(th2)
    if th < 1e-8:
        s = 1.0 - th2 / 6.0
        c = 0.5 - th2 / 24.0
    else:
        s = math.sin(th) / th
        c = (1.0 - math.cos(th)) / th2
    # E = I + s[w] + c[w]^2
    e00 = 1.0 - c * (wy * wy + wz * wz)
    e01 = -s * wz + c * wx * wy
    e02 = s * wy + c * wx * wz
    e10 = s * wz + c * wx * wy
    e11 = 1.0 - c * (wx * wx + wz * wz)
    e12 = -s * wx + c * wy * wz
    e20 = -s * wy + c * wx * wz
    e21 = s * wx + c * wy * wz
    e22 = 1.0 - c * (wx * wx + wy * wy)
    for j in range(3):
        r0 = pose[0, j]
        r1 = pose[1, j]
        r2 = pose[2, j]
        out[0, j] = e00 * r0 + e01 * r1 + e02 * r2
        out[1, j] = e10 * r0 + e11 * r1 + e12 * r2
        out[2, j] = e20 * r0 + e21 * r1 + e22 * r2
    out[0, 3] = pose[0, 3] + alpha * step[0]
    out[1, 3] = pose[1, 3] + alpha * step[1]
    out[2, 3] = pose[2, 3] + alpha * step[2]
    out[3, 0] = 0.0
    out[3, 1] = 0.0
    out[3, 2] = 0.0
    out[3, 3] = 1.0


@kernel(error_model="python")
def fk_newton(a, b, target, guess, tol, max_iter, pose, info, ws):  # pragma: no cover - compiled
    """Damped Newton forward kinematics on SE3.

    Solves ``L(T) = target`` for ``T`` starting at ``guess``; the result goes
    into ``pose (4,4)``. The Newton step solves ``Wᵀ·ξ = L(T) − target`` (since
    ``∂L/∂ξ = −Wᵀ``) and is applied as ``p += v``, ``R = exp([ω])·R``; when it
    does not reduce ``‖L − target‖`` it is damped (Levenberg–Marquardt on the
    normal equations, then step halving).

    ``info`` receives ``(status, iterations, max |residual| [m])``; ``ws`` is a
    preallocated float64 workspace of at least :data:`FK_WORKSPACE` entries, so
    a call allocates nothing.
    """
    w = ws[0:36].reshape((6, 6))
    wt = ws[36:72].reshape((6, 6))
    normal = ws[72:108].reshape((6, 6))
    tmp_w = ws[108:144].reshape((6, 6))
    work = ws[144:186].reshape((6, 7))
    trial = ws[186:202].reshape((4, 4))
    lengths = ws[202:208]
    res = ws[208:214]
    step = ws[214:220]
    rhs = ws[220:226]
    tmp_l = ws[226:232]
    tmp_r = ws[232:238]
    for i in range(4):
        for j in range(4):
            pose[i, j] = guess[i, j]
    worst, sq = _residual(pose, a, b, target, w, lengths, res)
    it = 0
    status = FK_MAX_ITER
    if not math.isfinite(worst):
        info[0] = FK_NOT_FINITE
        info[1] = 0
        info[2] = worst
        return
    while True:
        if worst <= tol:
            status = FK_OK
            break
        if it >= max_iter:
            status = FK_MAX_ITER
            break
        it += 1
        for i in range(6):
            for j in range(6):
                wt[i, j] = w[j, i]
        accepted = False
        if solve6(wt, res, step, work):
            alpha = 1.0
            for _ in range(4):
                _apply_step(pose, step, alpha, trial)
                w2, sq2 = _residual(trial, a, b, target, tmp_w, tmp_l, tmp_r)
                if sq2 < sq:
                    accepted = True
                    break
                alpha *= 0.5
        if not accepted:
            # Levenberg–Marquardt: (W Wᵀ + μ I) ξ = W res, μ growing
            tr = 0.0
            for i in range(6):
                for j in range(6):
                    s = 0.0
                    for k in range(6):
                        s += w[i, k] * w[j, k]
                    normal[i, j] = s
                tr += normal[i, i]
                s = 0.0
                for k in range(6):
                    s += w[i, k] * res[k]
                rhs[i] = s
            mu = 1e-6 * tr / 6.0
            for _ in range(12):
                for i in range(6):
                    normal[i, i] += mu
                ok = solve6(normal, rhs, step, work)
                for i in range(6):
                    normal[i, i] -= mu
                if ok:
                    _apply_step(pose, step, 1.0, trial)
                    w2, sq2 = _residual(trial, a, b, target, tmp_w, tmp_l, tmp_r)
                    if sq2 < sq:
                        accepted = True
                        break
                mu *= 10.0
        if not accepted:
            status = FK_SINGULAR
            break
        for i in range(4):
            for j in range(4):
                pose[i, j] = trial[i, j]
        for i in range(6):
            lengths[i] = tmp_l[i]
            res[i] = tmp_r[i]
            for j in range(6):
                w[i, j] = tmp_w[i, j]
        worst = w2
        sq = sq2
    info[0] = status
    info[1] = it
    info[2] = worst


@kernel(error_model="python")
def _dot3(a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    """``a·b`` summed as the library's 3×3 loops do (from 0.0, in index order)."""
    return ((0.0 + a0 * b0) + a1 * b1) + a2 * b2


@kernel(error_model="python")
def geometric_stiffness_into(pose, a, b, t, out):  # pragma: no cover - compiled
    """Geometric stiffness of the cables at fixed tensions ``t`` into ``out (6,6)``.

    ``K_geo = −∂(W·t)/∂ξ`` at fixed t (see :mod:`robocrane.statics`):
    ``Σ t_i [[P/L, −P[r]/L], [[r]P/L, −[r]P[r]/L − [u][r]]]`` with ``P = I − u uᵀ``.
    """
    # (the 3×3 temporaries are tuples in registers: nothing is allocated, so the
    # control cycle's tension kernels call this too)
    for i in range(6):
        for j in range(6):
            out[i, j] = 0.0
    for c in range(6):
        bx = b[c, 0]
        by = b[c, 1]
        bz = b[c, 2]
        r0 = pose[0, 0] * bx + pose[0, 1] * by + pose[0, 2] * bz
        r1 = pose[1, 0] * bx + pose[1, 1] * by + pose[1, 2] * bz
        r2 = pose[2, 0] * bx + pose[2, 1] * by + pose[2, 2] * bz
        l0 = a[c, 0] - (pose[0, 3] + r0)
        l1 = a[c, 1] - (pose[1, 3] + r1)
        l2 = a[c, 2] - (pose[2, 3] + r2)
        ln = math.sqrt(l0 * l0 + l1 * l1 + l2 * l2)
        u0 = l0 / ln
        u1 = l1 / ln
        u2 = l2 / ln
        tc = t[c]
        s = tc / ln
        # P = I − u uᵀ, [r], [u] (rows)
        pm = ((1.0 - u0 * u0, 0.0 - u0 * u1, 0.0 - u0 * u2),
              (0.0 - u1 * u0, 1.0 - u1 * u1, 0.0 - u1 * u2),
              (0.0 - u2 * u0, 0.0 - u2 * u1, 1.0 - u2 * u2))
        rx = ((0.0, -r2, r1), (r2, 0.0, -r0), (-r1, r0, 0.0))
        ux = ((0.0, -u2, u1), (u2, 0.0, -u0), (-u1, u0, 0.0))
        # pr = P [r]
        p0, p1, p2 = pm
        x0, x1, x2 = rx
        pr = ((_dot3(p0[0], p0[1], p0[2], x0[0], x1[0], x2[0]),
               _dot3(p0[0], p0[1], p0[2], x0[1], x1[1], x2[1]),
               _dot3(p0[0], p0[1], p0[2], x0[2], x1[2], x2[2])),
              (_dot3(p1[0], p1[1], p1[2], x0[0], x1[0], x2[0]),
               _dot3(p1[0], p1[1], p1[2], x0[1], x1[1], x2[1]),
               _dot3(p1[0], p1[1], p1[2], x0[2], x1[2], x2[2])),
              (_dot3(p2[0], p2[1], p2[2], x0[0], x1[0], x2[0]),
               _dot3(p2[0], p2[1], p2[2], x0[1], x1[1], x2[1]),
               _dot3(p2[0], p2[1], p2[2], x0[2], x1[2], x2[2])))
        for i in range(3):
            pi = pm[i]
            ri = rx[i]
            ui = ux[i]
            qi = pr[i]
            for j in range(3):
                out[i, j] += s * pi[j]
                out[i, 3 + j] -= s * qi[j]
                rp = _dot3(ri[0], ri[1], ri[2], pm[0][j], pm[1][j], pm[2][j])  # ([r] P)_ij
                rpr = _dot3(ri[0], ri[1], ri[2], pr[0][j], pr[1][j], pr[2][j])  # ([r] P [r])_ij
                urx = _dot3(ui[0], ui[1], ui[2], rx[0][j], rx[1][j], rx[2][j])  # ([u][r])_ij
                out[3 + i, j] += s * rp
                out[3 + i, 3 + j] -= s * rpr + tc * urx


@kernel(error_model="python")
def gravity_into(pose, gravity, masses, coms, w):  # pragma: no cover - compiled
    """Gravity wrench of the loads (``masses (k,)`` with centres of mass ``coms (k, 3)`` in
    {P}) about the platform origin in {B} into ``w (6,)``: ``f = Σ m·g``,
    ``m = Σ (R·c) × (m·g)``."""
    for i in range(6):
        w[i] = 0.0
    for k in range(masses.shape[0]):
        m = masses[k]
        cx = pose[0, 0] * coms[k, 0] + pose[0, 1] * coms[k, 1] + pose[0, 2] * coms[k, 2]
        cy = pose[1, 0] * coms[k, 0] + pose[1, 1] * coms[k, 1] + pose[1, 2] * coms[k, 2]
        cz = pose[2, 0] * coms[k, 0] + pose[2, 1] * coms[k, 1] + pose[2, 2] * coms[k, 2]
        fx = m * gravity[0]
        fy = m * gravity[1]
        fz = m * gravity[2]
        w[0] += fx
        w[1] += fy
        w[2] += fz
        w[3] += cy * fz - cz * fy
        w[4] += cz * fx - cx * fz
        w[5] += cx * fy - cy * fx
