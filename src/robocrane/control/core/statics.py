"""The compiled statics at a pose that several stages share (the QP, the exact check, the
torque paths).

* :func:`tension_state` — at a pose: W, the cable lengths, the static tensions t and
  their twist Jacobian ``J_t = W⁻¹·(K_geo + K_load)`` (see :mod:`robocrane.statics`,
  the readable reference these are tested against bit for bit or to rounding);
* :func:`~robocrane._kernels.gravity_into` — the gravity wrench of the loads about the
  platform origin (the library's, behind :func:`robocrane.statics.gravity_wrench`);
* :func:`lu6` / :func:`lu6_solve` / :func:`lu6_solve_columns` — W factored once for
  several right-hand sides, with the elimination of :func:`robocrane._kernels.solve6`;
* :func:`plane_rows` — the attachment points' distances below the upper plane;
* :func:`dynamic_tension_bound` — how much tension accelerating the loads within the
  platform's acceleration limits may add to or take from each cable.

Loads are given as ``masses (2,)`` and ``coms (2, 3)`` (platform, payload) in {P}.
"""

from __future__ import annotations

from robocrane._jit import kernel
from robocrane._kernels import geometric_stiffness_into as geometric_stiffness
from robocrane._kernels import gravity_into, structure_into
from robocrane.control.views import view2d

STATE_OK = 0
STATE_SINGULAR = 1

STATICS_WORKSPACE = 150
"""float64 entries of :func:`tension_state`'s workspace."""


@kernel(error_model="python")
def lu6(m, work, piv):  # pragma: no cover - compiled
    """Factor ``m`` (6×6) once for :func:`lu6_solve`: the elimination of
    :func:`robocrane._kernels.solve6` (same pivots, same singularity test), with each
    step's row multipliers kept below the diagonal of ``work (6, ≥6)`` and the pivot
    rows in ``piv (6,)`` (as floats).

    Solving several right-hand sides with one factorisation gives bit for bit what
    :func:`~robocrane._kernels.solve6` gives for each: the operations on a right-hand
    side are the same, in the same order. Returns False when singular.
    """
    scale = 0.0
    for i in range(6):
        for j in range(6):
            v = m[i, j]
            work[i, j] = v
            if abs(v) > scale:
                scale = abs(v)
    if not scale > 0.0:
        return False
    tiny = 1e-14 * scale
    for c in range(6):
        p = c
        best = abs(work[c, c])
        for r in range(c + 1, 6):
            if abs(work[r, c]) > best:
                best = abs(work[r, c])
                p = r
        if not best > tiny:
            return False
        piv[c] = p
        if p != c:
            for j in range(c, 6):
                tmp = work[c, j]
                work[c, j] = work[p, j]
                work[p, j] = tmp
        inv = 1.0 / work[c, c]
        for r in range(c + 1, 6):
            f = work[r, c] * inv
            # (column c below the diagonal is never read again by the elimination)
            work[r, c] = f
            if f != 0.0:
                for j in range(c + 1, 6):
                    work[r, j] -= f * work[c, j]
    return True


@kernel(error_model="python")
def lu6_solve(work, piv, y, x):  # pragma: no cover - compiled
    """``x`` solving ``m·x = y`` from :func:`lu6`'s factorisation; ``y (6,)`` is overwritten."""
    for c in range(6):
        p = int(piv[c])
        if p != c:
            tmp = y[c]
            y[c] = y[p]
            y[p] = tmp
        yc = y[c]
        for r in range(c + 1, 6):
            f = work[r, c]
            if f != 0.0:
                y[r] -= f * yc
    for i in range(5, -1, -1):
        s = y[i]
        for j in range(i + 1, 6):
            s -= work[i, j] * x[j]
        x[i] = s / work[i, i]


@kernel(error_model="python")
def lu6_solve_columns(work, piv, y):  # pragma: no cover - compiled
    """:func:`lu6_solve` for the six columns of ``y (6, 6)`` at once, in place (each
    column sees the same operations in the same order; interleaving them only lets
    the processor overlap the six dependency chains)."""
    for c in range(6):
        p = int(piv[c])
        if p != c:
            for j in range(6):
                tmp = y[c, j]
                y[c, j] = y[p, j]
                y[p, j] = tmp
        for r in range(c + 1, 6):
            f = work[r, c]
            if f != 0.0:
                for j in range(6):
                    y[r, j] -= f * y[c, j]
    for i in range(5, -1, -1):
        d = work[i, i]
        for j in range(6):
            s = y[i, j]
            for k in range(i + 1, 6):
                s -= work[i, k] * y[k, j]
            y[i, j] = s / d


@kernel(error_model="python")
def tension_state(pose, a, b, gravity, masses, coms, extra, w_mat, lengths, tens, jac,
                  ws):  # pragma: no cover - compiled
    """Fill W, lengths, static tensions and ``J_t``; ``extra (6,)`` is an added wrench.

    ``ws`` is a float64 workspace of :data:`STATICS_WORKSPACE` entries. Returns ``STATE_OK``
    or ``STATE_SINGULAR``. W is factored once (:func:`lu6`) for the tensions and the
    six columns of ``J_t``.
    """
    wext = ws[0:6]
    rhs = ws[6:12]
    work = view2d(ws, 18, 6, 7)
    kmat = view2d(ws, 60, 6, 6)
    piv = ws[96:102]
    structure_into(pose, a, b, w_mat, lengths)
    gravity_into(pose, gravity, masses, coms, wext)
    for i in range(6):
        rhs[i] = -(wext[i] + extra[i])
    if not lu6(w_mat, work, piv):
        return STATE_SINGULAR
    lu6_solve(work, piv, rhs, tens)
    geometric_stiffness(pose, a, b, tens, kmat)
    # K_load = −[f][R c] per load, in the rotational block
    for k in range(masses.shape[0]):
        m = masses[k]
        fx = m * gravity[0]
        fy = m * gravity[1]
        fz = m * gravity[2]
        cx = pose[0, 0] * coms[k, 0] + pose[0, 1] * coms[k, 1] + pose[0, 2] * coms[k, 2]
        cy = pose[1, 0] * coms[k, 0] + pose[1, 1] * coms[k, 1] + pose[1, 2] * coms[k, 2]
        cz = pose[2, 0] * coms[k, 0] + pose[2, 1] * coms[k, 1] + pose[2, 2] * coms[k, 2]
        # [f][c] = c fᵀ − (f·c) I
        fc = fx * cx + fy * cy + fz * cz
        f = (fx, fy, fz)
        c = (cx, cy, cz)
        for i in range(3):
            for j in range(3):
                v = c[i] * f[j]
                if i == j:
                    v -= fc
                kmat[3 + i, 3 + j] -= v
    for i in range(6):
        for j in range(6):
            jac[i, j] = kmat[i, j]
    lu6_solve_columns(work, piv, jac)
    return STATE_OK


@kernel(error_model="python")
def dynamic_tension_bound(pose, masses, coms, inertias, a_lin, a_ang, ws, w_inv_m,
                          out):  # pragma: no cover - compiled
    """``out_i = Σ_j |(W⁻¹ M)_ij|·a_j``: the largest change of cable ``i``'s tension that
    accelerating the loads at any ``(v̇, ω̇)`` with ``|v̇_j| ≤ a_lin``, ``|ω̇_j| ≤ a_ang``
    needs (rigid body; the velocity terms are left out: at the platform's speeds they
    are a small share). ``M`` is the loads' spatial inertia at the platform origin in
    {B}, ``[[m·I, −m[c]×], [m[c]×, Σ_k R·I_k·Rᵀ + m_k(|c_k|²I − c_k c_kᵀ)]]`` (``c_k =
    R·com_k``); ``w_inv_m (6, 6)`` receives ``W⁻¹ M``. ``ws`` is :func:`tension_state`'s
    workspace right after it factored W at ``pose``."""
    x = w_inv_m
    for i in range(6):
        for j in range(6):
            x[i, j] = 0.0
    for k in range(masses.shape[0]):
        m = masses[k]
        c0 = pose[0, 0] * coms[k, 0] + pose[0, 1] * coms[k, 1] + pose[0, 2] * coms[k, 2]
        c1 = pose[1, 0] * coms[k, 0] + pose[1, 1] * coms[k, 1] + pose[1, 2] * coms[k, 2]
        c2 = pose[2, 0] * coms[k, 0] + pose[2, 1] * coms[k, 1] + pose[2, 2] * coms[k, 2]
        c = (c0, c1, c2)
        cc = c0 * c0 + c1 * c1 + c2 * c2
        for i in range(3):
            x[i, i] += m
        # m[c]× (lower left): the moment about the origin of accelerating the mass
        x[3, 1] -= m * c2
        x[3, 2] += m * c1
        x[4, 0] += m * c2
        x[4, 2] -= m * c0
        x[5, 0] -= m * c1
        x[5, 1] += m * c0
        for i in range(3):
            for j in range(3):
                r = m * ((cc if i == j else 0.0) - c[i] * c[j])
                for a in range(3):
                    for b in range(3):
                        r += pose[i, a] * inertias[k, a, b] * pose[j, b]
                x[3 + i, 3 + j] += r
    for i in range(3):  # −m[c]× (upper right) is the lower left's transpose
        for j in range(3):
            x[j, 3 + i] = x[3 + i, j]
    work = view2d(ws, 18, 6, 7)
    piv = ws[96:102]
    lu6_solve_columns(work, piv, x)
    for i in range(6):
        s = 0.0
        for j in range(3):
            s += abs(x[i, j]) * a_lin + abs(x[i, 3 + j]) * a_ang
        out[i] = s


@kernel(error_model="python")
def plane_rows(pose, b, plane_n, plane_d, attach_r, dist):  # pragma: no cover - compiled
    """``attach_r = R·b_i`` and each attachment point's distance below the upper plane."""
    for i in range(6):
        s = 0.0
        for r in range(3):
            v = pose[r, 0] * b[i, 0] + pose[r, 1] * b[i, 1] + pose[r, 2] * b[i, 2]
            attach_r[i, r] = v
            s += plane_n[r] * (pose[r, 3] + v)
        dist[i] = s - plane_d
