"""A compiled dual active-set QP solver (Goldfarb–Idnani) for the cycle's small dense QP.

Solves::

    minimise ½ xᵀ H x + gᵀ x   subject to   lower ≤ [x; C x] ≤ upper

(H positive definite; stacked bounds, the first ``n`` on the variables, then
the ``m`` rows of ``C``; entries at or beyond ±:data:`INF_BOUND` are absent)
by the dual method of Goldfarb and Idnani (Math. Programming 27, 1983): start
at the unconstrained minimum ``x = −H⁻¹g``, repeatedly add the most violated
constraint, and take primal–dual steps that drop constraints whose multiplier
would turn negative, until no constraint is violated. Every iterate is optimal
for the constraints in its active set, so the method ends with an exact active
set (like DAQP) in a handful of iterations on the controller's QPs.

Linear algebra, with ``H = L Lᵀ`` (Cholesky) and each active normal ``a_i``
mapped to ``w_i = L⁻¹ a_i``: the active set's ``W = [w_i]`` is kept as an
orthonormal ``Q`` and upper-triangular ``R`` (modified Gram–Schmidt, twice),
recomputed from ``W`` when a constraint is dropped (at most ``n`` columns of
``n`` entries: cheaper than Givens bookkeeping at this size). For the entering
normal ``a_p`` with ``w_p = L⁻¹ a_p``: the dual step ``r = R⁻¹ Qᵀ w_p``, the
primal step ``z = L⁻ᵀ (w_p − Q Qᵀ w_p)``, and ``a_pᵀ z = ‖w_p − Q Qᵀ w_p‖²``
(zero when ``a_p`` depends on the active normals: a pure dual step).

Everything runs in caller-provided workspaces (:func:`workspace_sizes`); no
allocation, no exceptions.
"""

from __future__ import annotations

import math

from robocrane._jit import kernel
from robocrane.control.views import view2d

INF_BOUND = 1e19
"""Bounds at or beyond ± this are treated as absent (the solvers pass ±1e20)."""

GI_OK = 0
GI_INFEASIBLE = 1
GI_ITER_LIMIT = 2
GI_NOT_CONVEX = 3

#: settings vector layout: (primal_tol, iter_limit, dependency_tol)
SETTINGS = ("primal_tol", "iter_limit", "dependency_tol")


def workspace_sizes(n: int, m: int) -> tuple[int, int]:
    """(float64 entries, int64 entries) of the workspaces for ``n`` variables, ``m`` rows."""
    return 4 * n * n + 8 * n + 2 * m, n + 2


@kernel(error_model="python")
def _normal_dot(j, n, c, x):  # pragma: no cover - compiled
    """``a_j · x`` for stacked constraint ``j`` (a variable bound or a row of C)."""
    if j < n:
        return x[j]
    s = 0.0
    r = j - n
    for k in range(n):
        s += c[r, k] * x[k]
    return s


@kernel(error_model="python")
def _row_dots(c, y, m, n, out):  # pragma: no cover - compiled
    """``out[r] = c[r]·y`` for the ``m`` rows of ``c``, each summed from 0.0 in column
    order exactly as :func:`_normal_dot` does; the rows are accumulated side by side
    so that their independent sums overlap."""
    for r in range(m):
        out[r] = 0.0
    for k in range(n):
        yk = y[k]
        for r in range(m):
            out[r] += c[r, k] * yk


@kernel(error_model="python")
def _row_squares(c, m, n, out):  # pragma: no cover - compiled
    """``out[r] = c[r]·c[r]``, summed like :func:`_row_dots`."""
    for r in range(m):
        out[r] = 0.0
    for k in range(n):
        for r in range(m):
            out[r] += c[r, k] * c[r, k]


@kernel(error_model="python")
def _forward(lmat, j, n, c, side, out):  # pragma: no cover - compiled
    """``out = L⁻¹ (side·a_j)`` (forward substitution)."""
    for i in range(n):
        if j < n:
            v = side if i == j else 0.0
        else:
            v = side * c[j - n, i]
        for k in range(i):
            v -= lmat[i, k] * out[k]
        out[i] = v / lmat[i, i]


@kernel(error_model="python")
def _backward(lmat, v, n, out):  # pragma: no cover - compiled
    """``out = L⁻ᵀ v`` (back substitution)."""
    for i in range(n - 1, -1, -1):
        s = v[i]
        for k in range(i + 1, n):
            s -= lmat[k, i] * out[k]
        out[i] = s / lmat[i, i]


@kernel(error_model="python")
def _qr(wcols, k, n, q, rmat):  # pragma: no cover - compiled
    """Q R of the first ``k`` columns of ``wcols`` (modified Gram–Schmidt, reorthogonalised)."""
    for j in range(k):
        for i in range(n):
            q[i, j] = wcols[i, j]
        for i in range(k):
            rmat[i, j] = 0.0
        for _ in range(2):
            for p in range(j):
                d = 0.0
                for i in range(n):
                    d += q[i, p] * q[i, j]
                rmat[p, j] += d
                for i in range(n):
                    q[i, j] -= d * q[i, p]
        nrm = 0.0
        for i in range(n):
            nrm += q[i, j] * q[i, j]
        nrm = math.sqrt(nrm)
        rmat[j, j] = nrm
        if nrm > 0.0:
            for i in range(n):
                q[i, j] /= nrm


@kernel(error_model="python")
def gi_solve(h, g, c, lower, upper, x, ws, iws, settings):  # pragma: no cover - compiled
    """Solve the QP of the module docstring; the solution lands in ``x``.

    Args:
        h: (n, n) positive definite; g: (n,); c: (m, n); lower, upper: (n + m,).
        x: (n,) output.
        ws, iws: float64 / int64 workspaces (:func:`workspace_sizes`).
        settings: (primal_tol, iter_limit, dependency_tol).

    Returns:
        ``(status, iterations)``; status ``GI_OK`` when solved. ``iws[0]`` holds
        the size ``k`` of the final active set, ``iws[1]`` the iterations, ``iws[2:2+k]`` the active
        constraints (stacked index, ``+1``-based, negative for an upper bound),
        ``ws[4n²:4n²+k]`` their multipliers.
    """
    n = h.shape[0]
    m = c.shape[0]
    nn = n * n
    tol = settings[0]
    iter_limit = int(settings[1])
    dep_tol = settings[2]
    lmat = view2d(ws, 0, n, n)
    q = view2d(ws, nn, n, n)
    rmat = view2d(ws, 2 * nn, n, n)
    wcols = view2d(ws, 3 * nn, n, n)
    o = 4 * nn
    u = ws[o:o + n]
    o += n
    wp = ws[o:o + n]
    proj = ws[o + n:o + 2 * n]
    rr = ws[o + 2 * n:o + 3 * n]
    res = ws[o + 3 * n:o + 4 * n]
    z = ws[o + 4 * n:o + 5 * n]
    tmp = ws[o + 5 * n:o + 6 * n]
    o += 6 * n
    anorm = ws[o:o + n + m]
    o += n + m
    cx = ws[o:o + m]
    act = iws[2:2 + n]
    iws[0] = 0
    iws[1] = 0
    # Cholesky H = L Lᵀ
    for j in range(n):
        s = h[j, j]
        for k in range(j):
            s -= lmat[j, k] * lmat[j, k]
        if not s > 0.0:
            return GI_NOT_CONVEX, 0
        d = math.sqrt(s)
        lmat[j, j] = d
        for i in range(j + 1, n):
            s = h[i, j]
            for k in range(j):
                s -= lmat[i, k] * lmat[j, k]
            lmat[i, j] = s / d
        for i in range(j):
            lmat[i, j] = 0.0
    # unconstrained minimum x = −H⁻¹ g
    for i in range(n):
        v = -g[i]
        for k in range(i):
            v -= lmat[i, k] * tmp[k]
        tmp[i] = v / lmat[i, i]
    _backward(lmat, tmp, n, x)
    # constraint normal norms (for choosing the most violated in scaled terms)
    _row_squares(c, m, n, cx)
    for j in range(n + m):
        anorm[j] = 1.0 if j < n else math.sqrt(cx[j - n])
    k_act = 0
    iters = 0
    while True:
        # the most violated constraint (scaled by its normal's length)
        _row_dots(c, x, m, n, cx)
        worst = -tol
        p = -1
        side = 0.0
        for j in range(n + m):
            lo = lower[j]
            hi = upper[j]
            if lo <= -INF_BOUND and hi >= INF_BOUND:
                continue
            skip = False
            for a in range(k_act):
                if act[a] == j + 1 or act[a] == -(j + 1):
                    skip = True
                    break
            if skip:
                continue
            v = x[j] if j < n else cx[j - n]
            scale = anorm[j] if anorm[j] > 0.0 else 1.0
            if lo > -INF_BOUND:
                viol = (v - lo) / scale
                if viol < worst:
                    worst = viol
                    p = j
                    side = 1.0
            if hi < INF_BOUND:
                viol = (hi - v) / scale
                if viol < worst:
                    worst = viol
                    p = j
                    side = -1.0
        if p < 0:
            iws[0] = k_act
            iws[1] = iters
            return GI_OK, iters
        bound = lower[p] if side > 0.0 else upper[p]
        u_p = 0.0
        _forward(lmat, p, n, c, side, wp)
        wp2 = 0.0
        for i in range(n):
            wp2 += wp[i] * wp[i]
        while True:
            iters += 1
            if iters > iter_limit:
                iws[0] = k_act
                iws[1] = iters
                return GI_ITER_LIMIT, iters
            # proj = Qᵀ w_p, r = R⁻¹ proj, res = w_p − Q proj
            for a in range(k_act):
                s = 0.0
                for i in range(n):
                    s += q[i, a] * wp[i]
                proj[a] = s
            for a in range(k_act - 1, -1, -1):
                s = proj[a]
                for b in range(a + 1, k_act):
                    s -= rmat[a, b] * rr[b]
                rr[a] = s / rmat[a, a]
            zz = 0.0
            for i in range(n):
                s = wp[i]
                for a in range(k_act):
                    s -= q[i, a] * proj[a]
                res[i] = s
                zz += s * s
            # partial (dual) step: the first active multiplier to reach zero
            t1 = math.inf
            drop = -1
            for a in range(k_act):
                if rr[a] > 0.0:
                    t = u[a] / rr[a]
                    if t < t1:
                        t1 = t
                        drop = a
            s_p = side * (_normal_dot(p, n, c, x) - bound)
            t2 = math.inf
            if zz > dep_tol * wp2:
                t2 = -s_p / zz
                if t2 < 0.0:
                    t2 = 0.0
            t = t1 if t1 < t2 else t2
            if t == math.inf:
                iws[0] = k_act
                iws[1] = iters
                return GI_INFEASIBLE, iters
            if t2 < math.inf:
                _backward(lmat, res, n, z)
                for i in range(n):
                    x[i] += t * z[i]
            for a in range(k_act):
                u[a] -= t * rr[a]
            u_p += t
            if t2 <= t1:
                # full step: p joins the active set
                for i in range(n):
                    wcols[i, k_act] = wp[i]
                act[k_act] = (p + 1) if side > 0.0 else -(p + 1)
                u[k_act] = u_p
                k_act += 1
                _qr(wcols, k_act, n, q, rmat)
                break
            # partial step: drop the constraint whose multiplier reached zero
            for a in range(drop, k_act - 1):
                act[a] = act[a + 1]
                u[a] = u[a + 1]
                for i in range(n):
                    wcols[i, a] = wcols[i, a + 1]
            k_act -= 1
            _qr(wcols, k_act, n, q, rmat)
