"""Compiled kernels of the clearance model (:mod:`robocrane.control.clearance.model`): the
broad phase, the pair table's schedule between exact evaluations, the bodies'
placements and the distance gradients. None allocates."""

from __future__ import annotations

import math

from robocrane._jit import kernel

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
def clearance_gradient(w_obs, w_body, normal, dist, cable, pose, attach, exits, out,
                       row):  # pragma: no cover - compiled
    """Twist gradient ``out[row] (6,)`` of one pair's distance ``dist`` from its witness
    points (obstacle, body): the unit normal ``n`` from the obstacle's point to the
    body's — reversed when they overlap (``dist < 0``: each witness then lies inside the
    other body, so their difference points into the obstacle) — (``normal`` when they
    coincide) and, for a platform-fixed body (``cable < 0``),
    ``(n, (w_body − p) × n)``; for cable ``cable``, whose exit point is fixed, the
    same at the attachment point scaled by the witness's fraction along the cable.
    Returns False when the witness points coincide and ``normal`` is not finite."""
    nx = w_body[0] - w_obs[0]
    ny = w_body[1] - w_obs[1]
    nz = w_body[2] - w_obs[2]
    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
    if nn > 1e-12:
        if dist < 0.0:
            nn = -nn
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
