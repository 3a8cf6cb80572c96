"""Check: the exact (not linearised) feasibility of the next commanded pose (DESIGN §4,
step 5).

The QP keeps the *linearised* tensions, plane distances and clearances within their
limits; :func:`check_step` integrates its step and checks the exact tensions and
plane distances at the new pose, halving the step until they are within limits, so
an infeasible pose is never commanded. The obstacle clearances are not re-checked
here: the QP's velocity dampers keep them on distances evaluated exactly on a schedule
(:mod:`robocrane.control.clearance`), and ``robocrane soak`` checks them on the
simulated crane's true pose. :func:`finish_into` then makes the checked pose
the commanded one and computes the set-points from it: its cable lengths (what the
drives are sent: the verified pose, nothing else), the commanded cable speeds and
their rate.
"""

from __future__ import annotations

import math

from robocrane._jit import kernel
from robocrane._kernels import _apply_step, gravity_into, solve6, structure_into
from robocrane.control.core.qp import BIT_EXACT_CHECK
from robocrane.control.views import view2d

CHECK_WORKSPACE = 120
"""float64 entries of :func:`check_step`'s workspace."""


@kernel(error_model="python")
def check_step(pose, xi, dt, a, b, gravity, masses, coms, extra, t_min, t_max, plane_n,
               plane_d, d_min, max_halvings, out_pose, out_t, ws):  # pragma: no cover
    """Exact feasibility of ``pose ⊕ ξ·dt``; halve the step until feasible.

    The step is accepted when every exact tension at the new pose lies in
    ``[t_min, t_max]`` and every attachment point is at least
    ``min(d_min, its current distance)`` below the upper plane (so a platform
    already closer than ``d_min`` may move away but not closer).

    Returns:
        The fraction of the step taken (1, 1/2, … or 0 when even the smallest
        step fails; then ``out_pose`` is ``pose`` itself).
    """
    w_mat = view2d(ws, 0, 6, 6)
    lengths = ws[36:42]
    wext = ws[42:48]
    rhs = ws[48:54]
    work = view2d(ws, 54, 6, 7)
    dist_now = ws[96:102]
    for i in range(6):
        bx = b[i, 0]
        by = b[i, 1]
        bz = b[i, 2]
        px = pose[0, 3] + pose[0, 0] * bx + pose[0, 1] * by + pose[0, 2] * bz
        py = pose[1, 3] + pose[1, 0] * bx + pose[1, 1] * by + pose[1, 2] * bz
        pz = pose[2, 3] + pose[2, 0] * bx + pose[2, 1] * by + pose[2, 2] * bz
        dist_now[i] = plane_n[0] * px + plane_n[1] * py + plane_n[2] * pz - plane_d
    scale = 1.0
    for _ in range(max_halvings + 1):
        _apply_step(pose, xi, scale * dt, out_pose)
        ok = True
        for i in range(6):
            bx = b[i, 0]
            by = b[i, 1]
            bz = b[i, 2]
            px = out_pose[0, 3] + out_pose[0, 0] * bx + out_pose[0, 1] * by + out_pose[0, 2] * bz
            py = out_pose[1, 3] + out_pose[1, 0] * bx + out_pose[1, 1] * by + out_pose[1, 2] * bz
            pz = out_pose[2, 3] + out_pose[2, 0] * bx + out_pose[2, 1] * by + out_pose[2, 2] * bz
            d = plane_n[0] * px + plane_n[1] * py + plane_n[2] * pz - plane_d
            if d < min(d_min, dist_now[i]) - 1e-12:
                ok = False
                break
        if ok:
            structure_into(out_pose, a, b, w_mat, lengths)
            gravity_into(out_pose, gravity, masses, coms, wext)
            for i in range(6):
                rhs[i] = -(wext[i] + extra[i])
            if solve6(w_mat, rhs, out_t, work):
                for i in range(6):
                    t = out_t[i]
                    if not (t >= t_min and t <= t_max) or not math.isfinite(t):
                        ok = False
                        break
            else:
                ok = False
        if ok:
            return scale
        scale *= 0.5
    for i in range(4):
        for j in range(4):
            out_pose[i, j] = pose[i, j]
    return 0.0


@kernel(error_model="python")
def tension_margin(tensions, t_min, t_max):  # pragma: no cover - compiled
    """(smallest margin inside [t_min, t_max] [N], its cable)."""
    best = math.inf
    k = 0
    for i in range(6):
        m = min(tensions[i] - t_min, t_max - tensions[i])
        if m < best:
            best = m
            k = i
    return best, k


@kernel(error_model="python")
def finish_into(model, settings, cmd, q, chk, ws, qp_ok):  # pragma: no cover - compiled
    """After the QP, in one call: the exact check of ``cmd.pose ⊕ cmd.xi·dt``
    (:func:`check_step`), the checked pose as the commanded one, the set-points, and the
    smallest tension margin.

    ``cmd.xi`` is scaled in place by the accepted fraction; ``cmd.lengths`` becomes the
    checked pose's cable lengths (the set-points), ``cmd.lspeed`` the commanded cable
    speeds and ``cmd.laccel`` their change over the cycle. ``chk`` receives the
    fraction, the smallest margin [N] and its cable (both only when the fraction is
    positive), and the status
    bits: the QP's ``q.active`` (when ``qp_ok``) plus ``exact-check`` when the step was
    shortened. The commanded cable speeds are ``−Wᵀξ`` with the QP's W (at the pose the
    step started from), as the QP's speed and acceleration rows saw them.
    """
    dt = settings.qp.dt_s
    frac = check_step(cmd.pose, cmd.xi, dt, model.base_points, model.platform_points,
                      model.gravity, model.masses, model.coms, model.extra, model.t_min_n,
                      model.t_max_n, model.plane_n, model.plane_d, model.min_plane_distance_m,
                      settings.max_halvings, chk.pose, chk.tensions, ws.check)
    pose = cmd.pose
    for i in range(4):
        for j in range(4):
            cmd.start[i, j] = pose[i, j]
            pose[i, j] = chk.pose[i, j]
    for i in range(6):
        cmd.xi[i] *= frac
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += q.w_mat[j, i] * cmd.xi[j]
        cmd.laccel[i] = (-s - cmd.lspeed_prev[i]) / dt
        cmd.lspeed[i] = -s
        cmd.lspeed_prev[i] = -s
    chk.fraction = frac
    if frac > 0.0:
        m, k = tension_margin(chk.tensions, model.t_min_n, model.t_max_n)
        chk.min_margin_n = m
        chk.limiting_cable = k
    a = model.base_points
    b = model.platform_points
    for i in range(6):
        lx = a[i, 0] - (pose[0, 3] + pose[0, 0] * b[i, 0] + pose[0, 1] * b[i, 1]
                        + pose[0, 2] * b[i, 2])
        ly = a[i, 1] - (pose[1, 3] + pose[1, 0] * b[i, 0] + pose[1, 1] * b[i, 1]
                        + pose[1, 2] * b[i, 2])
        lz = a[i, 2] - (pose[2, 3] + pose[2, 0] * b[i, 0] + pose[2, 1] * b[i, 1]
                        + pose[2, 2] * b[i, 2])
        cmd.lengths[i] = math.sqrt(lx * lx + ly * ly + lz * lz)
    bits = q.active if qp_ok else 0
    if frac < 1.0:
        bits |= 1 << BIT_EXACT_CHECK
    chk.active = bits


@kernel(error_model="python")
def check_stage(state, qp_ok):  # pragma: no cover - compiled
    """:func:`finish_into` on the packed state."""
    s = state[0]
    finish_into(s.model, s.settings, s.cmd, s.qp, s.check, s.ws, qp_ok)
