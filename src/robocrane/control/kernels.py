"""Compiled per-cycle kernels of the controller (no allocation outside the workspaces).

* :func:`tension_state` — at a pose: W, the static tensions t and their
  twist Jacobian ``J_t = W⁻¹·(K_geo + K_load)`` (see :mod:`robocrane.statics`);
* :func:`check_step` — the exact check after the QP: integrate the step, compute
  the exact tensions and plane distances at the new pose, and halve the step
  until they are within limits (an infeasible pose is never commanded).

Loads are given as ``masses (2,)`` and ``coms (2, 3)`` (platform, payload) in {P}.
"""

from __future__ import annotations

import math

import numpy as np

from robocrane._jit import kernel
from robocrane._kernels import _apply_step, solve6, structure_into
from robocrane._kernels import geometric_stiffness_into as geometric_stiffness
from robocrane.control.views import view2d

STATE_OK = 0
STATE_SINGULAR = 1


@kernel(error_model="python")
def gravity_into(pose, gravity, masses, coms, w):  # pragma: no cover - compiled
    """Gravity wrench of the loads about the platform origin in {B} into ``w (6,)``."""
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

    ``ws`` is a float64 workspace of at least 150 entries. Returns ``STATE_OK``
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
def unwrap_lengths(raw, last_raw, total, bits, cpm, home_lengths, lengths, lengths_prev,
                   lspeed, dt):  # pragma: no cover - compiled
    """Encoder stage: raw wrapping counters → continuous counts → lengths and speeds.

    ``total`` (int64) accumulates the shortest signed differences modulo
    ``2**bits``; lengths are ``home + total / counts_per_m``. Returns the
    largest length change of this cycle [m] (the encoder-jump check).
    """
    mask = (1 << bits) - 1 if bits < 64 else -1
    half = 1 << (bits - 1) if bits < 64 else 0
    worst = 0.0
    for i in range(6):
        if bits < 64:
            d = (raw[i] - last_raw[i]) & mask
            if d >= half:
                d -= 1 << bits
        else:
            d = raw[i] - last_raw[i]
        last_raw[i] = raw[i]
        total[i] += d
        length = home_lengths[i] + total[i] / cpm[i]
        change = length - lengths_prev[i]
        if abs(change) > worst or not math.isfinite(change):
            worst = abs(change) if math.isfinite(change) else math.inf
        lengths[i] = length
        lspeed[i] = change / dt
        lengths_prev[i] = length
    return worst


SENSE_OK = 0
SENSE_JUMP = 1
SENSE_FORCE = 2
SENSE_DRIVE = 3
SENSE_AXES = 4
SENSE_CELLS = 5
#: layout of the sense stage's scalar parameters (:func:`sense`)
SENSE_PARAMS = ("dt", "encoder_jump_m", "force_range_n", "fs_channel", "fs_offset_v",
                "fs_scale_v_per_m", "fs_stiffness_n_m", "cell_offset_v", "cell_scale_v_per_n",
                "has_analog", "stopping_fault_mask")


@kernel(error_model="python")
def sense(raw, last_raw, total, bits, cpm, home_lengths, lengths, lengths_prev, lspeed,
          volts, cells, t_meas, fault_flags, axes_in, axes, params,
          out):  # pragma: no cover - compiled
    """The sense stage's arithmetic in one call: :func:`unwrap_lengths`, :func:`analog_sense`
    (when ``params`` says there are analog inputs), the operator axes copied into ``axes``,
    and the plausibility checks in the controller's order.

    ``out`` receives ``(largest length change [m], contact force [N], any stopping drive
    fault)``. Returns the first failed check (``SENSE_JUMP``, ``SENSE_FORCE``,
    ``SENSE_AXES``, ``SENSE_CELLS``; ``SENSE_DRIVE`` is reported through ``out[2]`` for
    the caller to weigh against the mode) or ``SENSE_OK``.
    """
    dt = params[0]
    jump = unwrap_lengths(raw, last_raw, total, bits, cpm, home_lengths, lengths, lengths_prev,
                          lspeed, dt)
    fz = 0.0
    if params[9] != 0.0:
        fz = analog_sense(volts, np.int64(params[3]), params[4], params[5], params[6], cells,
                          params[7], params[8], t_meas)
    mask = np.int64(params[10])
    drive = 0.0
    for i in range(fault_flags.shape[0]):
        if fault_flags[i] & mask:
            drive = 1.0
    axes_ok = True
    for i in range(6):
        v = axes_in[i]
        axes[i] = v
        if not math.isfinite(v):
            axes_ok = False
    cells_ok = True
    for i in range(cells.shape[0]):
        if not math.isfinite(t_meas[i]):
            cells_ok = False
    out[0] = jump
    out[1] = fz
    out[2] = drive
    if not math.isfinite(jump) or jump > params[1]:
        return SENSE_JUMP
    if not (math.isfinite(fz) and abs(fz) < params[2]):
        return SENSE_FORCE
    if not axes_ok:
        return SENSE_AXES
    if not cells_ok:
        return SENSE_CELLS
    return SENSE_OK


@kernel(error_model="python")
def setpoint_counts(lengths, home_lengths, cpm, bits, out):  # pragma: no cover - compiled
    """Cable-length set-points → raw counter values (rounded, wrapped to ``bits``)."""
    mask = (1 << bits) - 1 if bits < 64 else -1
    for i in range(6):
        c = np.int64(round((lengths[i] - home_lengths[i]) * cpm[i]))
        out[i] = c & mask if bits < 64 else c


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
def active_mask(c, lower, upper, x, inf, tol, group_rows, clearance_row):  # pragma: no cover
    """Bit mask of constraint groups active at ``x`` (group = row // group_rows;
    rows from ``clearance_row`` on form one group)."""
    mask = 0
    for r in range(c.shape[0]):
        v = 0.0
        for j in range(c.shape[1]):
            v += c[r, j] * x[j]
        lo = lower[r]
        hi = upper[r]
        act = (lo > -inf and v - lo <= tol * (1.0 + abs(lo))) or (
            hi < inf and hi - v <= tol * (1.0 + abs(hi)))
        if act:
            g = clearance_row // group_rows if r >= clearance_row else r // group_rows
            mask |= 1 << g
    return mask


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


@kernel(error_model="python")
def analog_sense(volts, force_channel, offset_v, scale_v_per_m, stiffness_n_m, cells,
                 cell_offset_v, cell_scale_v_per_n, t_meas):  # pragma: no cover - compiled
    """A/D stage: the contact force [N] (``force_channel < 0``: none) and the load-cell
    tensions into ``t_meas`` [N]. Returns the force."""
    fz = 0.0
    if force_channel >= 0:
        fz = (volts[force_channel] - offset_v) / scale_v_per_m * stiffness_n_m
    for i in range(cells.shape[0]):
        t_meas[i] = (volts[cells[i]] - cell_offset_v) / cell_scale_v_per_n
    return fz


@kernel(error_model="python")
def crane_box_gap(pose, a, b, reach, obs_lo, obs_hi):  # pragma: no cover - compiled
    """Smallest distance between the crane's bounding box (exit points, attachment
    points, the platform body within ``reach`` of its origin) and any obstacle box [m]."""
    lo0 = pose[0, 3] - reach
    lo1 = pose[1, 3] - reach
    lo2 = pose[2, 3] - reach
    hi0 = pose[0, 3] + reach
    hi1 = pose[1, 3] + reach
    hi2 = pose[2, 3] + reach
    for i in range(6):
        for r in range(3):
            x = pose[r, 3] + pose[r, 0] * b[i, 0] + pose[r, 1] * b[i, 1] + pose[r, 2] * b[i, 2]
            for v in (x, a[i, r]):
                if r == 0:
                    lo0 = min(lo0, v)
                    hi0 = max(hi0, v)
                elif r == 1:
                    lo1 = min(lo1, v)
                    hi1 = max(hi1, v)
                else:
                    lo2 = min(lo2, v)
                    hi2 = max(hi2, v)
    best = math.inf
    for k in range(obs_lo.shape[0]):
        g0 = max(obs_lo[k, 0] - hi0, lo0 - obs_hi[k, 0], 0.0)
        g1 = max(obs_lo[k, 1] - hi1, lo1 - obs_hi[k, 1], 0.0)
        g2 = max(obs_lo[k, 2] - hi2, lo2 - obs_hi[k, 2], 0.0)
        best = min(best, math.sqrt(g0 * g0 + g1 * g1 + g2 * g2))
    return best


@kernel(error_model="python")
def broad_phase(pose, exits, attach_local, fixed_local, fixed_radius, cable_frac, obs_pos,
                obs_rot, obs_half, body_gap):  # pragma: no cover - compiled
    """Bounding-sphere gaps between each body and each obstacle's box into ``body_gap``.

    Bodies are the platform-fixed ones (sphere of ``fixed_radius[k]`` about
    ``p + R·fixed_local[k]``), then the six cables, each covered by spheres of
    radius ``|seg|/(2·S)`` at fractions ``cable_frac`` (S of them) from the exit
    point to the attachment point (the smallest gap of its spheres counts). The
    gap is the exact point-to-box distance in the obstacle's frame minus the
    sphere radius. Returns the smallest gap (``inf`` without obstacles).
    """
    n_fixed = fixed_local.shape[0]
    n_obs = obs_pos.shape[0]
    n_s = cable_frac.shape[0]
    best = math.inf
    for bi in range(n_fixed + 6):
        for oi in range(n_obs):
            body_gap[bi, oi] = math.inf
    for bi in range(n_fixed + 6):
        i = bi - n_fixed
        sx = sy = sz = 0.0
        n_sph = 1
        if i >= 0:
            n_sph = n_s
            lx, ly, lz = attach_local[i, 0], attach_local[i, 1], attach_local[i, 2]
            sx = pose[0, 3] + pose[0, 0] * lx + pose[0, 1] * ly + pose[0, 2] * lz - exits[i, 0]
            sy = pose[1, 3] + pose[1, 0] * lx + pose[1, 1] * ly + pose[1, 2] * lz - exits[i, 1]
            sz = pose[2, 3] + pose[2, 0] * lx + pose[2, 1] * ly + pose[2, 2] * lz - exits[i, 2]
        for k in range(n_sph):
            if i < 0:
                lx, ly, lz = fixed_local[bi, 0], fixed_local[bi, 1], fixed_local[bi, 2]
                qx = pose[0, 3] + pose[0, 0] * lx + pose[0, 1] * ly + pose[0, 2] * lz
                qy = pose[1, 3] + pose[1, 0] * lx + pose[1, 1] * ly + pose[1, 2] * lz
                qz = pose[2, 3] + pose[2, 0] * lx + pose[2, 1] * ly + pose[2, 2] * lz
                radius = fixed_radius[bi]
            else:
                f = cable_frac[k]
                qx = exits[i, 0] + f * sx
                qy = exits[i, 1] + f * sy
                qz = exits[i, 2] + f * sz
                radius = math.sqrt(sx * sx + sy * sy + sz * sz) / (2 * n_s)
            for oi in range(n_obs):
                dx = qx - obs_pos[oi, 0]
                dy = qy - obs_pos[oi, 1]
                dz = qz - obs_pos[oi, 2]
                e2 = 0.0
                for j in range(3):
                    loc = dx * obs_rot[oi, 0, j] + dy * obs_rot[oi, 1, j] + dz * obs_rot[oi, 2, j]
                    ex = abs(loc) - obs_half[oi, j]
                    if ex > 0.0:
                        e2 += ex * ex
                gap = math.sqrt(e2) - radius
                if gap < body_gap[bi, oi]:
                    body_gap[bi, oi] = gap
                if gap < best:
                    best = gap
    return best


@kernel(error_model="python")
def finish_step(pose_cmd, xi, dt, a, b, gravity, masses, coms, extra, t_min, t_max, plane_n,
                plane_d, d_min, max_halvings, pose_next, tensions_next, ws, w_mat, lspeed_cmd,
                lspeed_prev, xi_prev, lengths_next, info):  # pragma: no cover - compiled
    """After the QP, in one call: the exact check (:func:`check_step`), the commanded pose
    and cable speeds, and the smallest tension margin.

    ``xi`` is scaled in place by the accepted fraction; ``pose_cmd`` becomes the
    checked pose; ``lengths_next`` its cable lengths. ``info`` receives
    ``(fraction, min margin [N], limiting cable)``.
    """
    frac = check_step(pose_cmd, xi, dt, a, b, gravity, masses, coms, extra, t_min, t_max,
                      plane_n, plane_d, d_min, max_halvings, pose_next, tensions_next, ws)
    for i in range(4):
        for j in range(4):
            pose_cmd[i, j] = pose_next[i, j]
    for i in range(6):
        xi[i] *= frac
    for i in range(6):
        s = 0.0
        for j in range(6):
            s += w_mat[j, i] * xi[j]
        lspeed_cmd[i] = -s
        lspeed_prev[i] = -s
        xi_prev[i] = xi[i]
    info[0] = frac
    if frac > 0.0:
        m, k = tension_margin(tensions_next, t_min, t_max)
        info[1] = m
        info[2] = k
    # cable lengths of the commanded pose
    for i in range(6):
        lx = a[i, 0] - (pose_cmd[0, 3] + pose_cmd[0, 0] * b[i, 0] + pose_cmd[0, 1] * b[i, 1]
                        + pose_cmd[0, 2] * b[i, 2])
        ly = a[i, 1] - (pose_cmd[1, 3] + pose_cmd[1, 0] * b[i, 0] + pose_cmd[1, 1] * b[i, 1]
                        + pose_cmd[1, 2] * b[i, 2])
        lz = a[i, 2] - (pose_cmd[2, 3] + pose_cmd[2, 0] * b[i, 0] + pose_cmd[2, 1] * b[i, 1]
                        + pose_cmd[2, 2] * b[i, 2])
        lengths_next[i] = math.sqrt(lx * lx + ly * ly + lz * lz)


PAIR_CANDIDATE = 0
"""Column of a pair's state: inside the broad phase's horizon at the last discovery."""
PAIR_VALID = 1
"""Column of a pair's state: has an exact distance since it became a candidate."""
PAIR_AGE = 2
"""Column of a pair's state: cycles since its last exact evaluation."""
PAIR_ACTIVE = 3
"""Column of a pair's state: its last exact distance was close enough to matter to
the QP (set by the evaluation; only active pairs fill rows)."""


@kernel(error_model="python")
def clearance_discover(body_gap, horizon, gap, state):  # pragma: no cover - compiled
    """Take the broad phase's bounding gaps ``body_gap (bodies, obstacles)`` as the
    pairs' (pair ``p = body·obstacles + obstacle``): a pair within ``horizon`` is a
    candidate, and one that was not a candidate before has no exact distance yet;
    the others are dropped. Returns the number of candidates."""
    n_obs = body_gap.shape[1]
    n = 0
    for bi in range(body_gap.shape[0]):
        for oi in range(n_obs):
            p = bi * n_obs + oi
            g = body_gap[bi, oi]
            gap[p] = g
            if g <= horizon:
                if state[p, PAIR_CANDIDATE] == 0:
                    state[p, PAIR_CANDIDATE] = 1
                    state[p, PAIR_VALID] = 0
                    state[p, PAIR_ACTIVE] = 0
                n += 1
            else:
                state[p, PAIR_CANDIDATE] = 0
                state[p, PAIR_VALID] = 0
                state[p, PAIR_ACTIVE] = 0
    return n


@kernel(error_model="python")
def clearance_advance(dist, exact, grad, gap, state, xi, dt, every, reach, rest_above,
                      urgent_gap, pick, credit):  # pragma: no cover - compiled
    """One cycle of the pair table between exact evaluations, in place.

    The evaluated candidates' distances move along their gradients by the last
    step's twist (``d += dt·(∇d·ξ)``) and age by one cycle. A pair *rests* while
    its last exact distance, less ``reach`` [m] per cycle of age, stays above
    ``rest_above`` (the caller's band where its distance could matter, plus a
    margin for the wait before its next evaluation). Then the pairs to evaluate
    exactly this cycle go into ``pick``: every candidate without a distance whose
    bounding gap is at most ``urgent_gap``, and this cycle's share of the pairs due
    (those without a distance and those not resting) — ``credit[0]`` accumulates
    the pairs due per cycle, and each cycle takes its whole multiples of ``every``
    — those without a distance first (smallest gap first), then the active ones that have mattered
    longest since their last evaluation (cycles of age beyond their rest; lowest
    index on ties). Returns how many pairs were picked.
    """
    n = dist.shape[0]
    due = 0
    for p in range(n):
        if state[p, PAIR_CANDIDATE] == 0:
            continue
        if state[p, PAIR_VALID] != 0:
            s = 0.0
            for j in range(6):
                s += grad[p, j] * xi[j]
            dist[p] += dt * s
            state[p, PAIR_AGE] += 1
            if exact[p] - reach * state[p, PAIR_AGE] > rest_above:
                continue  # resting
        due += 1
    k = 0
    for p in range(n):
        if state[p, PAIR_CANDIDATE] != 0 and state[p, PAIR_VALID] == 0 and gap[p] <= urgent_gap:
            pick[k] = p
            k += 1
    credit[0] += due
    budget = credit[0] // every
    credit[0] -= budget * every
    for _ in range(budget):
        best = -1
        best_new = False
        best_key = 0.0
        for p in range(n):
            if state[p, PAIR_CANDIDATE] == 0:
                continue
            new = state[p, PAIR_VALID] == 0
            if not new and exact[p] - reach * state[p, PAIR_AGE] > rest_above:
                continue  # resting
            taken = False
            for i in range(k):
                if pick[i] == p:
                    taken = True
                    break
            if taken:
                continue
            if new:
                key = gap[p]
                better = not best_new or key < best_key
            else:
                # cycles since its distance began to matter (the end of its rest)
                key = float(state[p, PAIR_AGE])
                if reach > 0.0 and exact[p] > rest_above:
                    key -= (exact[p] - rest_above) / reach
                better = best < 0 or (not best_new and key > best_key)
            if better:
                best = p
                best_new = new
                best_key = key
        if best < 0:
            break
        pick[k] = best
        k += 1
    return k


@kernel(error_model="python")
def clearance_gather(
    dist, grad, state, horizon, grad_out, dist_out, which_out
):  # pragma: no cover - compiled
    """The active candidate pairs within ``horizon``, closest first (lower index on
    ties), into the rows of ``grad_out``/``dist_out`` (their pair indices into
    ``which_out``), as many as there are rows. Returns the number of rows filled."""
    n = dist.shape[0]
    last_d = -math.inf
    last_p = -1
    k = 0
    while k < dist_out.shape[0] and k < which_out.shape[0]:
        best = -1
        best_d = math.inf
        for p in range(n):
            if (state[p, PAIR_CANDIDATE] == 0 or state[p, PAIR_VALID] == 0
                    or state[p, PAIR_ACTIVE] == 0):
                continue
            d = dist[p]
            if not d <= horizon or d > best_d or (d == best_d and best >= 0):
                continue
            if d < last_d or (d == last_d and p <= last_p):
                continue
            best = p
            best_d = d
        if best < 0:
            break
        dist_out[k] = best_d
        for j in range(6):
            grad_out[k, j] = grad[best, j]
        which_out[k] = best
        last_d = best_d
        last_p = best
        k += 1
    return k


@kernel(error_model="python")
def clearance_frames(pose, exits, attach_local, fixed_local, attach, seg_len, fixed_pos,
                     cable_rot, cable_pos, rot):  # pragma: no cover - compiled
    """Placements of the clearance bodies at ``pose``: its rotation ``rot (3,3)`` (the
    platform-fixed bodies'), the attachment points
    ``attach (6,3) = p + R·b``, the cables' lengths ``seg_len (6,)``, the
    platform-fixed bodies' centres ``fixed_pos (nf,3) = p + R·c`` and each cable's
    capsule frame (``cable_rot (6,3,3)``: z along exit → attachment, x = the
    normalised ``e × z`` with ``e = e_x`` unless z is within ~25° of it (then
    ``e_y``), y = z × x; ``cable_pos (6,3)``: the cable's midpoint). A cable
    shorter than 1e-9 m gets length 0 and no frame."""
    for r in range(3):
        for c in range(3):
            rot[r, c] = pose[r, c]
    for i in range(6):
        for r in range(3):
            attach[i, r] = pose[r, 3] + (pose[r, 0] * attach_local[i, 0]
                                         + pose[r, 1] * attach_local[i, 1]
                                         + pose[r, 2] * attach_local[i, 2])
    for k in range(fixed_local.shape[0]):
        for r in range(3):
            fixed_pos[k, r] = pose[r, 3] + (pose[r, 0] * fixed_local[k, 0]
                                            + pose[r, 1] * fixed_local[k, 1]
                                            + pose[r, 2] * fixed_local[k, 2])
    for i in range(6):
        sx = attach[i, 0] - exits[i, 0]
        sy = attach[i, 1] - exits[i, 1]
        sz = attach[i, 2] - exits[i, 2]
        length = math.sqrt(sx * sx + sy * sy + sz * sz)
        seg_len[i] = length
        for r in range(3):
            cable_pos[i, r] = (attach[i, r] + exits[i, r]) / 2.0
        if length < 1e-9:
            seg_len[i] = 0.0
            continue
        zx, zy, zz = sx / length, sy / length, sz / length
        if abs(zx) < 0.9:  # e = e_x: e × z = (0, −z_z, z_y)
            xx, xy, xz = 0.0, -zz, zy
        else:  # e = e_y: e × z = (z_z, 0, −z_x)
            xx, xy, xz = zz, 0.0, -zx
        nx = math.sqrt(xx * xx + xy * xy + xz * xz)
        xx, xy, xz = xx / nx, xy / nx, xz / nx
        cable_rot[i, 0, 0] = xx
        cable_rot[i, 1, 0] = xy
        cable_rot[i, 2, 0] = xz
        cable_rot[i, 0, 1] = zy * xz - zz * xy
        cable_rot[i, 1, 1] = zz * xx - zx * xz
        cable_rot[i, 2, 1] = zx * xy - zy * xx
        cable_rot[i, 0, 2] = zx
        cable_rot[i, 1, 2] = zy
        cable_rot[i, 2, 2] = zz


@kernel(error_model="python")
def clearance_gradient(w_obs, w_body, normal, cable, pose, attach, exits, out,
                       row):  # pragma: no cover - compiled
    """Twist gradient ``out[row] (6,)`` of one pair's distance from its witness points
    (obstacle, body): the unit normal ``n`` from the obstacle's point to the body's
    (``normal`` when they coincide) and, for a platform-fixed body (``cable < 0``),
    ``(n, (w_body − p) × n)``; for cable ``cable``, whose exit point is fixed, the
    same at the attachment point scaled by the witness's fraction along the cable.
    Returns False when the witness points coincide and ``normal`` is not finite."""
    nx = w_body[0] - w_obs[0]
    ny = w_body[1] - w_obs[1]
    nz = w_body[2] - w_obs[2]
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn > 1e-12:
        nx, ny, nz = nx / nn, ny / nn, nz / nn
    else:
        nx, ny, nz = normal[0], normal[1], normal[2]
        if not (math.isfinite(nx) and math.isfinite(ny) and math.isfinite(nz)):
            return False
    if cable < 0:
        lx, ly, lz = w_body[0] - pose[0, 3], w_body[1] - pose[1, 3], w_body[2] - pose[2, 3]
        scale = 1.0
    else:
        svx = attach[cable, 0] - exits[cable, 0]
        svy = attach[cable, 1] - exits[cable, 1]
        svz = attach[cable, 2] - exits[cable, 2]
        f = ((w_body[0] - exits[cable, 0]) * svx + (w_body[1] - exits[cable, 1]) * svy
             + (w_body[2] - exits[cable, 2]) * svz) / (svx * svx + svy * svy + svz * svz)
        scale = min(1.0, max(0.0, f))
        lx = attach[cable, 0] - pose[0, 3]
        ly = attach[cable, 1] - pose[1, 3]
        lz = attach[cable, 2] - pose[2, 3]
    out[row, 0] = scale * nx
    out[row, 1] = scale * ny
    out[row, 2] = scale * nz
    out[row, 3] = scale * (ly * nz - lz * ny)
    out[row, 4] = scale * (lz * nx - lx * nz)
    out[row, 5] = scale * (lx * ny - ly * nx)
    return True
