"""The controller's one QP per cycle, in the platform twist (plus slacks).

Decision variable ``x = (ξ, s)``: the twist ``ξ = (v, ω)`` (base frame) held
over the next cycle ``dt``, and six slacks ``s ≥ 0`` that let the soft
cable-acceleration limits give when nothing else can.

Objective::

    ½ w∥·(dᵀy − |y_des|)² + ½ w⊥·‖(I − d dᵀ) y‖² + ½ μ‖ξ − ξ_prev‖² + ½ ρ‖s‖² + ½ ε‖ξ‖²

in the scaled twist ``y = S·ξ`` (``S = diag(√tracking)``, so metres per second
and radians per second are weighed by their per-axis weights), with ``d`` the
unit direction of ``y_des = S·ξ_des``. Deviating from the commanded direction
costs ``w⊥ = direction_weight·w∥``, slowing down along it only ``w∥``: when a
limit is in the way the platform slows and stops rather than sliding off in
a direction the operator did not ask for (a translation does not turn into a
tilt). ``ξ_des`` already carries the operator's command in the chosen frame
and, in force mode, the admittance law along platform Z.

Constraints, linearised at the commanded pose T (rows of ``C``):

* tensions ``t + dt·J_t·ξ ∈ [t_min + margin, t_max − margin]`` written as a
  velocity damper: ``dt·J_t·ξ ≥ min(γ·(lo − t), 0)`` and ``≤ max(γ·(hi − t), 0)``,
  so the platform slows as it nears a limit, stops at the margin, and can
  always move away (zero motion is always feasible);
* cable speeds ``|−Wᵀξ| ≤ v_max``;
* cable accelerations ``|−Wᵀξ − L̇_prev| ≤ a_max·dt`` (soft, with the slacks);
* the distance of every attachment point below the upper plane (the seed's
  tension blow-up check): ``dt·[n; r_i × n]·ξ ≥ min(γ·(d_min − d_i), 0)``;
* obstacle clearances ``dt·∇d_k·ξ ≥ min(γ·(d_safe − d_k), 0)`` for up to
  :data:`MAX_CLEARANCE_ROWS` close pairs (unused rows are free);
* bounds: platform speed limits on v and ω; ``s ≥ 0``.

The arrays are allocated once; :func:`fill_qp` (compiled) rewrites them in
place each cycle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from robocrane._jit import kernel
from robocrane.control.dualqp import GI_OK, gi_solve
from robocrane.control.kernels import (
    STATE_OK,
    active_mask,
    finish_step,
    plane_rows,
    tension_state,
)
from robocrane.control.solvers import INF, QPSolver

FloatArray = NDArray[np.float64]

N_VARS = 12
MAX_CLEARANCE_ROWS = 12
ROW_TENSION = 0
ROW_SPEED = 6
ROW_ACCEL_LO = 12
ROW_ACCEL_HI = 18
ROW_PLANE = 24
ROW_CLEARANCE = 30
N_ROWS = ROW_CLEARANCE + MAX_CLEARANCE_ROWS

#: names of the constraint groups, for the status's active-constraint report
GROUPS = ("tension", "cable-speed", "cable-accel", "cable-accel", "upper-plane", "clearance")


@dataclass(frozen=True)
class QPWeights:
    """Objective weights and limit gains.

    Attributes:
        tracking: per-axis weights on ``ξ − ξ_des`` (v in (m/s)⁻², ω in (rad/s)⁻²).
        smoothness: μ on ``‖ξ − ξ_prev‖²``.
        slack: ρ on the acceleration slacks.
        regularisation: ε on ``‖ξ‖²`` (keeps H positive definite when a weight is 0).
        damper_gain: γ ∈ (0, 1], the fraction of the distance to a limit that one
            cycle may close.
        direction_weight: w⊥ / w∥, the cost of leaving the commanded direction
            relative to slowing down along it.
    """

    tracking: tuple[float, float, float, float, float, float] = (1.0, 1.0, 1.0, 4.0, 4.0, 4.0)
    smoothness: float = 0.05
    slack: float = 1e4
    regularisation: float = 1e-6
    damper_gain: float = 0.1
    direction_weight: float = 100.0


PARAMS = ("smoothness", "slack", "regularisation", "damper_gain", "dt", "t_lo", "t_hi",
          "cable_speed", "cable_accel", "min_plane_distance", "clearance", "platform_speed",
          "platform_angular_speed", "direction_weight")
"""The scalars :func:`fill_qp` reads from its ``params`` array, in order."""
P_CLEARANCE = 10


@kernel(error_model="python")
def fill_qp(h, g, c, l, u, lb, ub,  # outputs  # pragma: no cover - compiled
            w_mat, t_lo_est, t_hi_est, j_t, attach_r, plane_n, plane_d, xi_des, xi_prev,
            lspeed_prev, clear_grad, clear_d, n_clear, weights, params):
    """Write the QP of the module docstring into preallocated arrays (no allocation).

    ``t_lo_est``/``t_hi_est`` are the tension estimates the lower/upper limits act
    on (the statics at the commanded pose, or the nearer of statics and load cell).
    ``params`` packs the scalars (:data:`PARAMS`).
    """
    mu = params[0]
    rho = params[1]
    eps = params[2]
    gamma = params[3]
    dt = params[4]
    t_lo = params[5]
    t_hi = params[6]
    v_cable = params[7]
    a_cable = params[8]
    d_min = params[9]
    d_safe = params[10]
    v_plat = params[11]
    w_plat = params[12]
    w_perp = params[13]
    for i in range(N_VARS):
        g[i] = 0.0
        for j in range(N_VARS):
            h[i, j] = 0.0
    # direction of the scaled desired twist
    norm2 = 0.0
    for i in range(6):
        norm2 += weights[i] * xi_des[i] * xi_des[i]
    norm = math.sqrt(norm2)
    for i in range(6):
        si = math.sqrt(weights[i])
        di = si * xi_des[i] / norm if norm > 1e-12 else 0.0
        for j in range(6):
            sj = math.sqrt(weights[j])
            dj = sj * xi_des[j] / norm if norm > 1e-12 else 0.0
            # S (w∥ d dᵀ + w⊥ (I − d dᵀ)) S with w∥ = 1
            h[i, j] = si * sj * ((1.0 - w_perp) * di * dj + (w_perp if i == j else 0.0))
        h[i, i] += mu + eps
        g[i] = -norm * si * di - mu * xi_prev[i]
        h[6 + i, 6 + i] = rho
    for r in range(N_ROWS):
        for j in range(N_VARS):
            c[r, j] = 0.0
    for i in range(6):
        # tensions (velocity damper around the current tensions)
        for j in range(6):
            c[ROW_TENSION + i, j] = dt * j_t[i, j]
        lo = gamma * (t_lo - t_lo_est[i])
        hi = gamma * (t_hi - t_hi_est[i])
        l[ROW_TENSION + i] = lo if lo < 0.0 else 0.0
        u[ROW_TENSION + i] = hi if hi > 0.0 else 0.0
        # cable speeds L̇ = −Wᵀ ξ
        for j in range(6):
            c[ROW_SPEED + i, j] = -w_mat[j, i]
            c[ROW_ACCEL_LO + i, j] = -w_mat[j, i]
            c[ROW_ACCEL_HI + i, j] = -w_mat[j, i]
        l[ROW_SPEED + i] = -v_cable
        u[ROW_SPEED + i] = v_cable
        c[ROW_ACCEL_LO + i, 6 + i] = 1.0
        l[ROW_ACCEL_LO + i] = lspeed_prev[i] - a_cable * dt
        u[ROW_ACCEL_LO + i] = INF
        c[ROW_ACCEL_HI + i, 6 + i] = -1.0
        l[ROW_ACCEL_HI + i] = -INF
        u[ROW_ACCEL_HI + i] = lspeed_prev[i] + a_cable * dt
        # attachment point i below the upper plane: ḋ = n·(v + ω × r) = n·v + (r × n)·ω
        rx = attach_r[i, 0]
        ry = attach_r[i, 1]
        rz = attach_r[i, 2]
        nx = plane_n[0]
        ny = plane_n[1]
        nz = plane_n[2]
        c[ROW_PLANE + i, 0] = dt * nx
        c[ROW_PLANE + i, 1] = dt * ny
        c[ROW_PLANE + i, 2] = dt * nz
        c[ROW_PLANE + i, 3] = dt * (ry * nz - rz * ny)
        c[ROW_PLANE + i, 4] = dt * (rz * nx - rx * nz)
        c[ROW_PLANE + i, 5] = dt * (rx * ny - ry * nx)
        lo = gamma * (d_min - plane_d[i])
        l[ROW_PLANE + i] = lo if lo < 0.0 else 0.0
        u[ROW_PLANE + i] = INF
    for k in range(MAX_CLEARANCE_ROWS):
        r = ROW_CLEARANCE + k
        if k < n_clear:
            for j in range(6):
                c[r, j] = dt * clear_grad[k, j]
            lo = gamma * (d_safe - clear_d[k])
            l[r] = lo if lo < 0.0 else 0.0
        else:
            l[r] = -INF
        u[r] = INF
    for i in range(3):
        lb[i] = -v_plat
        ub[i] = v_plat
        lb[3 + i] = -w_plat
        ub[3 + i] = w_plat
        lb[6 + i] = 0.0
        ub[6 + i] = INF
        lb[9 + i] = 0.0
        ub[9 + i] = INF


class TwistQP:
    """The per-cycle QP: arrays built once, rewritten in place, one persistent solver."""

    def __init__(self, solver: QPSolver,
                 arrays: tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]
                 | None = None) -> None:
        """``arrays``: optional storage for ``(h, g, c, lower, upper)`` (shapes
        ``(12, 12)``, ``(12,)``, ``(42, 12)``, ``(54,)``, ``(54,)``; e.g. views into
        the controller's packed state), initialised here."""
        self.solver = solver
        if arrays is None:
            arrays = (np.empty((N_VARS, N_VARS)), np.empty(N_VARS),
                      np.empty((N_ROWS, N_VARS)), np.empty(N_VARS + N_ROWS),
                      np.empty(N_VARS + N_ROWS))
        self.h, self.g, self.c, self.lower, self.upper = arrays
        self.h[:] = np.eye(N_VARS)
        self.g[:] = 0.0
        self.c[:] = 0.0
        # stacked bounds (variables first, then rows) with views for each part
        self.lower[:] = -INF
        self.upper[:] = INF
        self.lb, self.l = self.lower[:N_VARS], self.lower[N_VARS:]
        self.ub, self.u = self.upper[:N_VARS], self.upper[N_VARS:]
        self.lb[:6], self.ub[:6] = -1.0, 1.0
        self.lb[6:] = 0.0
        self.solver.setup(self.h, self.g, self.c, self.lower, self.upper)
        self.x = self.solver.x

    def solve(self) -> int:
        """Solve the data currently in the arrays; returns the solver status (0 = solved)."""
        return self.solver.solve(self.h, self.g, self.c, self.lower, self.upper)

    def active_groups(self, tol: float = 1e-7) -> int:
        """Bit mask of the constraint groups (:data:`GROUPS`) active at the solution."""
        return int(active_mask(self.c, self.l, self.u, self.x, INF, tol, 6, ROW_CLEARANCE))


@kernel(error_model="python")
def prepare_qp(pose, a, b, gravity, masses, coms, extra, w_mat, lengths, tensions, j_t,
               ws_state, plane_n, plane_d, attach_r, plane_dist, t_meas, use_cells, t_lo_est,
               t_hi_est, h, g, c, l, u, lb, ub, xi_des, xi_prev, lspeed_prev, clear_grad,
               clear_d, n_clear, weights, params):  # pragma: no cover - compiled
    """Everything the QP needs at the commanded pose, in one call: W, the static tensions
    and their Jacobian, the plane rows, the tension estimates the limits act on (the
    nearer of statics and load cell when ``use_cells``), then :func:`fill_qp`.

    Returns the :func:`~robocrane.control.kernels.tension_state` status.
    """
    state = tension_state(pose, a, b, gravity, masses, coms, extra, w_mat, lengths, tensions,
                          j_t, ws_state)
    plane_rows(pose, b, plane_n, plane_d, attach_r, plane_dist)
    for i in range(6):
        if use_cells:
            t_lo_est[i] = min(tensions[i], t_meas[i])
            t_hi_est[i] = max(tensions[i], t_meas[i])
        else:
            t_lo_est[i] = tensions[i]
            t_hi_est[i] = tensions[i]
    fill_qp(h, g, c, l, u, lb, ub, w_mat, t_lo_est, t_hi_est, j_t, attach_r, plane_n,
            plane_dist, xi_des, xi_prev, lspeed_prev, clear_grad, clear_d, n_clear, weights,
            params)
    return state


QP_OK = 0
QP_SINGULAR = 1
QP_FAILED = 2


@kernel(error_model="python")
def prepare_solve_qp(pose, a, b, gravity, masses, coms, extra, w_mat, lengths, tensions, j_t,
                     ws_state, plane_n, plane_d, attach_r, plane_dist, t_meas, use_cells,
                     t_lo_est, t_hi_est, h, g, c, lower, upper, xi_des, xi_prev, lspeed_prev,
                     clear_grad, clear_d, n_clear, weights, params, x, gi_ws, gi_iws,
                     gi_settings, x_scratch, xi):  # pragma: no cover - compiled
    """:func:`prepare_qp` and the compiled dual active-set solve
    (:func:`~robocrane.control.dualqp.gi_solve`) in one call.

    On success the solution lands in ``x`` and its twist part in ``xi``;
    otherwise ``x`` keeps the last solution and ``xi`` is zero. Returns
    ``QP_OK``, ``QP_SINGULAR`` (no statics at the commanded pose) or ``QP_FAILED``.
    """
    nv = h.shape[0]
    state = prepare_qp(pose, a, b, gravity, masses, coms, extra, w_mat, lengths, tensions, j_t,
                       ws_state, plane_n, plane_d, attach_r, plane_dist, t_meas, use_cells,
                       t_lo_est, t_hi_est, h, g, c, lower[nv:], upper[nv:], lower[:nv],
                       upper[:nv], xi_des, xi_prev, lspeed_prev, clear_grad, clear_d, n_clear,
                       weights, params)
    for i in range(6):
        xi[i] = 0.0
    if state != STATE_OK:
        return QP_SINGULAR
    status, _iters = gi_solve(h, g, c, lower, upper, x_scratch, gi_ws, gi_iws, gi_settings)
    if status != GI_OK:
        return QP_FAILED
    for i in range(nv):
        if not math.isfinite(x_scratch[i]):
            return QP_FAILED
    for i in range(nv):
        x[i] = x_scratch[i]
    for i in range(6):
        xi[i] = x[i]
    return QP_OK


@kernel(error_model="python")
def finish_qp_step(pose_cmd, xi, dt, a, b, gravity, masses, coms, extra, t_min, t_max, plane_n,
                   plane_d, d_min, max_halvings, pose_next, tensions_next, ws, w_mat,
                   lspeed_cmd, lspeed_prev, xi_prev, lengths_next, info, c, lower, upper, x,
                   qp_ok):  # pragma: no cover - compiled
    """The check stage in one call: :func:`~robocrane.control.kernels.finish_step`, then
    (when the QP was solved) the bit mask of active constraint groups
    (:meth:`TwistQP.active_groups`, tolerance 1e-7) into ``info[3]``."""
    finish_step(pose_cmd, xi, dt, a, b, gravity, masses, coms, extra, t_min, t_max, plane_n,
                plane_d, d_min, max_halvings, pose_next, tensions_next, ws, w_mat, lspeed_cmd,
                lspeed_prev, xi_prev, lengths_next, info)
    nv = x.shape[0]
    mask = 0
    if qp_ok:
        mask = active_mask(c, lower[nv:], upper[nv:], x, INF, 1e-7, 6, ROW_CLEARANCE)
    info[3] = mask
