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

Constraints, linearised at the commanded pose T, are declared once in
:data:`BLOCKS` (rows of ``C``, in this order):

* ``tension`` — ``t + dt·J_t·ξ ∈ [t_min + margin, t_max − margin]`` narrowed by the
  dynamic bound (what accelerating within the platform's limits may take or add,
  :func:`~robocrane.control.core.statics.dynamic_tension_bound`), written as a
  velocity damper: ``dt·J_t·ξ ≥ min(γ·(lo − t), 0)`` and ``≤ max(γ·(hi − t), 0)``,
  so the platform slows as it nears a limit, stops at the margin, and can
  always move away (zero motion is always feasible);
* ``cable-speed`` — ``|−Wᵀξ| ≤ v_max``, braking-bounded as the dampers are;
* ``cable-accel`` — ``|−Wᵀξ − L̇_prev| ≤ a_max·dt`` (soft, with the slacks);
* ``upper-plane`` — the distance of every attachment point below the upper plane
  (the seed's tension blow-up check): ``dt·[n; r_i × n]·ξ ≥ min(γ·(d_min − d_i), 0)``;
* ``clearance`` — obstacle clearances ``dt·∇d_k·ξ ≥ min(γ·(d_safe − d_k), 0)`` for up
  to :data:`MAX_CLEARANCE_ROWS` close pairs (unused rows are free);

and bounds: the platform speed limits on v and ω, braking-bounded too; ``s ≥ 0``.

Every damper is also bounded by braking (:func:`damper_lower`): a row whose rate with
the last twist ``ξ_prev`` was beyond its damper bound may come back only as fast as
braking along the path at the platform's acceleration limits brings it (a limit met at
speed is met braking, not with a jolt): the braking twist ``(1 − κ)·ξ_prev``
(:func:`braking_share`) meets every such bound at once within the acceleration limits,
and zero motion stays feasible. The speed limits are bounded the same way
(:func:`speed_lower`): a platform handed over faster than they allow — from the
stiffness mode, whose spring does not know them — is slowed at the acceleration limits,
not stopped short (that jolt slackened a cable).

**Adding a constraint** is one :class:`ConstraintBlock` in :data:`BLOCKS` (its name,
its number of rows, its fill kernel, the parameters it reads) plus the fill kernel:
the row offsets, :data:`N_ROWS`, the parameter record :data:`QP_PARAMS`, the
row → block map behind the active-constraint report and the status names are all
derived from the table. A fill kernel gets exactly its own rows (``c``, ``lower``,
``upper`` views of its block) and the inputs as typed records; it writes every entry
of its rows and loops over ``c.shape[0]``, so it cannot reach a neighbour's rows
(and with ``NUMBA_BOUNDSCHECK=1`` an overrun is an ``IndexError``).

:func:`reference_problem` builds the same ``H, g, C, l, u`` in plain numpy from this
docstring, independently of the kernels (:meth:`TwistQP.as_problem` gives it as a
``qpsolvers.Problem``); the tests hold the two together.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import literal_unroll
from numpy.typing import NDArray

from robocrane._jit import kernel
from robocrane.control.core.statics import (
    STATE_OK,
    dynamic_tension_bound,
    plane_rows,
    tension_state,
)
from robocrane.control.dualqp import GI_OK, gi_solve
from robocrane.control.solvers import INF, STATUS_OK, QPSolver

FloatArray = NDArray[np.float64]

N_VARS = 12
"""Decision variables: the twist (6) and the six acceleration slacks."""
N_TWIST = 6
MAX_CLEARANCE_ROWS = 12
"""Rows reserved for the closest obstacle pairs."""


@dataclass(frozen=True)
class QPParam:
    """A scalar the QP's kernels read from the parameter record :data:`QP_PARAMS`.

    Attributes:
        name: its field in the record.
        doc: what it is, with its unit.
        value: its value from ``(crane, settings)`` (set once when the controller is
            built; the controller may rewrite a field each cycle, e.g. the clearance).
    """

    name: str
    doc: str
    value: Callable[[Any, Any], float]


def damper_gain(crane: Any, settings: Any) -> float:
    """γ: the settings' ``qp.damper_gain``, or ``dt / T_stop`` by default (the platform's
    time to stop from full speed at its acceleration limits)."""
    g = settings.qp.damper_gain
    if g is not None:
        return float(g)
    return min(1.0, settings.period_s / crane.limits.stopping_time_s)


#: every parameter of the QP, objective and blocks alike (one field each in QP_PARAMS)
PARAMS: tuple[QPParam, ...] = (
    QPParam("dt_s", "control period dt [s]", lambda c, s: s.period_s),
    QPParam("smoothness", "μ on ‖ξ − ξ_prev‖²", lambda c, s: s.qp.smoothness),
    QPParam("slack", "ρ on the acceleration slacks", lambda c, s: s.qp.slack),
    QPParam("regularisation", "ε on ‖ξ‖²", lambda c, s: s.qp.regularisation),
    QPParam("direction_weight", "w⊥ / w∥", lambda c, s: s.qp.direction_weight),
    QPParam("damper_gain", "γ of the velocity dampers (by default dt over the platform's "
            "stopping time)", lambda c, s: damper_gain(c, s)),
    QPParam("t_lo_n", "lowest tension the QP keeps: t_min + margin [N]",
            lambda c, s: c.cables.t_min_n + c.safety.tension_margin_n),
    QPParam("t_hi_n", "highest tension the QP keeps: t_max − margin [N]",
            lambda c, s: c.cables.t_max_n - c.safety.tension_margin_n),
    QPParam("t_alarm_n", "a load cell above this halts motion that would raise it [N]",
            lambda c, s: (c.cables.t_max_n - c.safety.tension_margin_n
                          if s.tension_alarm_n is None else s.tension_alarm_n)),
    QPParam("cable_speed_m_s", "cable speed limit [m/s]", lambda c, s: c.limits.cable_speed_m_s),
    QPParam("cable_accel_m_s2", "cable acceleration limit [m/s²]",
            lambda c, s: c.limits.cable_accel_m_s2),
    QPParam("min_plane_distance_m", "safety distance below the upper plane [m]",
            lambda c, s: c.safety.min_plane_distance_m),
    QPParam("clearance_m", "clearance kept from obstacles (per cycle: the mode's) [m]",
            lambda c, s: s.clearance_m),
    QPParam("platform_speed_m_s", "platform speed limit [m/s]",
            lambda c, s: c.limits.platform_speed_m_s),
    QPParam("platform_angular_speed_rad_s", "platform angular speed limit [rad/s]",
            lambda c, s: c.limits.platform_angular_speed_rad_s),
    QPParam("platform_accel_m_s2", "platform acceleration limit (the dynamic tension "
            "bound) [m/s²]", lambda c, s: c.limits.platform_accel_m_s2),
    QPParam("platform_angular_accel_rad_s2", "platform angular acceleration limit [rad/s²]",
            lambda c, s: c.limits.platform_angular_accel_rad_s2),
)

QP_PARAMS = np.dtype([(p.name, np.float64) for p in PARAMS], align=True)
"""The parameter record the QP's kernels read by name (generated from :data:`PARAMS`)."""


# -- the constraint blocks ------------------------------------------------------------
# Each fill kernel: ``fill(c, lower, upper, q, cmd, p)`` with ``c (rows, N_VARS)``,
# ``lower``/``upper (rows,)`` its block's views, ``q`` the QP record (statics at the
# commanded pose, clearance rows), ``cmd`` the command record (ξ_prev, L̇_prev), ``p`` the
# parameter record. It writes every entry of its rows.

@kernel(error_model="python")
def braking_share(xi_prev, dt, a_lin, a_ang):  # pragma: no cover - compiled
    """``κ``: the share of the last twist ``ξ_prev`` the platform can shed in one cycle
    braking along its path at the acceleration limits, ``min(1, min_j a_j·dt/|ξ_prev_j|)``
    (1 at rest). The braking twist ``(1 − κ)·ξ_prev`` stays within the limits in every
    component, so it meets every braking bound at once (:func:`_braking`)."""
    share = 1.0
    for j in range(N_TWIST):
        v = abs(xi_prev[j])
        room = (a_lin if j < 3 else a_ang) * dt
        if v * share > room:
            share = room / v
    return share


@kernel(error_model="python")
def _braking(row, xi_prev, dt, a_lin, a_ang):  # pragma: no cover - compiled
    """``(rate, step)`` of a damper row ``row (N_VARS,)``: its rate with the last twist,
    and how much braking along the path at the platform's acceleration limits changes
    it in one cycle (``κ·|rate|``, :func:`braking_share`). Not the most the row could
    change (``dt·Σ_j |row_j|·a_j``, a corner of the acceleration box): the QP would take
    that change along whichever components track best, decelerating one of them at
    several times its limit, and the platform's elastic mode rings (a hand-over from
    the stiffness mode beyond the tension band slackened a cable that way)."""
    rate = 0.0
    for j in range(N_TWIST):
        rate += row[j] * xi_prev[j]
    return rate, abs(rate) * braking_share(xi_prev, dt, a_lin, a_ang)


@kernel(error_model="python")
def damper_lower(row, lo, xi_prev, p):  # pragma: no cover - compiled
    """A velocity damper's lower bound on its row: ``min(γ·lo, 0)`` — the approach slows
    as the distance ``lo`` (to the limit, negative inside) closes and never forbids
    standing still — but never more than the platform can brake: a row whose last rate
    was below that may rise only by what braking along the path at the acceleration
    limits gives in one cycle (:func:`_braking`; a limit met at speed — the platform
    started beyond it, an estimate jumped — is met braking at the limits, not with a
    jolt)."""
    d = p.damper_gain * lo
    if d > 0.0:
        d = 0.0
    rate, step = _braking(row, xi_prev, p.dt_s, p.platform_accel_m_s2,
                          p.platform_angular_accel_rad_s2)
    return min(d, rate + step)


@kernel(error_model="python")
def damper_upper(row, hi, xi_prev, p):  # pragma: no cover - compiled
    """:func:`damper_lower` for an upper bound: ``max(min(γ·hi, …), rate − step)``."""
    d = p.damper_gain * hi
    if d < 0.0:
        d = 0.0
    rate, step = _braking(row, xi_prev, p.dt_s, p.platform_accel_m_s2,
                          p.platform_angular_accel_rad_s2)
    return max(d, rate - step)


_DAMPER_READS = ("dt_s", "damper_gain", "platform_accel_m_s2", "platform_angular_accel_rad_s2")
"""The parameters every damper row reads (:func:`damper_lower`)."""


@kernel(error_model="python")
def speed_lower(row, limit, xi_prev, dt, a_lin, a_ang):  # pragma: no cover - compiled
    """A speed limit's lower bound on its row, ``−limit``, but never more than the
    platform can brake: a row whose last rate was below it may rise only by what braking
    along the path at the acceleration limits gives in one cycle (:func:`_braking`)."""
    rate, step = _braking(row, xi_prev, dt, a_lin, a_ang)
    return min(-limit, rate + step)


@kernel(error_model="python")
def speed_upper(row, limit, xi_prev, dt, a_lin, a_ang):  # pragma: no cover - compiled
    """:func:`speed_lower` for the upper bound: ``max(limit, rate − step)``."""
    rate, step = _braking(row, xi_prev, dt, a_lin, a_ang)
    return max(limit, rate - step)


_BRAKING_READS = ("dt_s", "platform_accel_m_s2", "platform_angular_accel_rad_s2")
"""The parameters a braking-bounded speed limit reads (:func:`speed_lower`)."""


@kernel(error_model="python")
def fill_tension(c, lower, upper, q, cmd, p):  # pragma: no cover - compiled
    """Tensions as a velocity damper around their estimates ``t_lo_est``/``t_hi_est``."""
    for i in range(c.shape[0]):
        for j in range(c.shape[1]):
            c[i, j] = 0.0
        for j in range(N_TWIST):
            c[i, j] = p.dt_s * q.j_t[i, j]
        lower[i] = damper_lower(c[i], p.t_lo_n - q.t_lo_est[i], cmd.xi_prev, p)
        upper[i] = damper_upper(c[i], p.t_hi_n - q.t_hi_est[i], cmd.xi_prev, p)


@kernel(error_model="python")
def fill_cable_speed(c, lower, upper, q, cmd, p):  # pragma: no cover - compiled
    """Cable speeds ``L̇ = −Wᵀξ`` within ``±v_max`` (braking-bounded: :func:`speed_lower`)."""
    for i in range(c.shape[0]):
        for j in range(c.shape[1]):
            c[i, j] = 0.0
        for j in range(N_TWIST):
            c[i, j] = -q.w_mat[j, i]
        lower[i] = speed_lower(c[i], p.cable_speed_m_s, cmd.xi_prev, p.dt_s,
                               p.platform_accel_m_s2, p.platform_angular_accel_rad_s2)
        upper[i] = speed_upper(c[i], p.cable_speed_m_s, cmd.xi_prev, p.dt_s,
                               p.platform_accel_m_s2, p.platform_angular_accel_rad_s2)


@kernel(error_model="python")
def fill_cable_accel(c, lower, upper, q, cmd, p):  # pragma: no cover - compiled
    """Cable accelerations, soft: rows ``i < 6`` ``−Wᵀξ + s ≥ L̇_prev − a_max·dt``, rows
    ``6 + i`` ``−Wᵀξ − s ≤ L̇_prev + a_max·dt`` (slack ``s_i`` in both)."""
    n = c.shape[0] // 2
    for r in range(c.shape[0]):
        for j in range(c.shape[1]):
            c[r, j] = 0.0
        i = r if r < n else r - n
        for j in range(N_TWIST):
            c[r, j] = -q.w_mat[j, i]
        if r < n:
            c[r, N_TWIST + i] = 1.0
            lower[r] = cmd.lspeed_prev[i] - p.cable_accel_m_s2 * p.dt_s
            upper[r] = INF
        else:
            c[r, N_TWIST + i] = -1.0
            lower[r] = -INF
            upper[r] = cmd.lspeed_prev[i] + p.cable_accel_m_s2 * p.dt_s


@kernel(error_model="python")
def fill_upper_plane(c, lower, upper, q, cmd, p):  # pragma: no cover - compiled
    """Attachment point i below the upper plane: ``ḋ = n·v + (r × n)·ω`` as a damper."""
    for i in range(c.shape[0]):
        for j in range(c.shape[1]):
            c[i, j] = 0.0
        rx = q.attach_r[i, 0]
        ry = q.attach_r[i, 1]
        rz = q.attach_r[i, 2]
        nx = q.plane_n[0]
        ny = q.plane_n[1]
        nz = q.plane_n[2]
        dt = p.dt_s
        c[i, 0] = dt * nx
        c[i, 1] = dt * ny
        c[i, 2] = dt * nz
        c[i, 3] = dt * (ry * nz - rz * ny)
        c[i, 4] = dt * (rz * nx - rx * nz)
        c[i, 5] = dt * (rx * ny - ry * nx)
        lower[i] = damper_lower(c[i], p.min_plane_distance_m - q.plane_dist[i], cmd.xi_prev,
                                p)
        upper[i] = INF


@kernel(error_model="python")
def fill_clearance(c, lower, upper, q, cmd, p):  # pragma: no cover - compiled
    """The ``q.n_clear`` closest obstacle pairs as dampers; the other rows are free."""
    for k in range(c.shape[0]):
        for j in range(c.shape[1]):
            c[k, j] = 0.0
        if k < q.n_clear:
            for j in range(N_TWIST):
                c[k, j] = p.dt_s * q.clear_grad[k, j]
            lower[k] = damper_lower(c[k], p.clearance_m - q.clear_d[k], cmd.xi_prev, p)
        else:
            lower[k] = -INF
        upper[k] = INF


@dataclass(frozen=True)
class ConstraintBlock:
    """One group of QP rows.

    Attributes:
        name: its name in the status's active-constraint report.
        rows: how many rows it has.
        fill: the compiled kernel that writes them (see the comment above the kernels).
        reads: the :data:`PARAMS` fields the kernel reads.
    """

    name: str
    rows: int
    fill: Any
    reads: tuple[str, ...]


BLOCKS: tuple[ConstraintBlock, ...] = (
    ConstraintBlock("tension", 6, fill_tension, (*_DAMPER_READS, "t_lo_n", "t_hi_n")),
    ConstraintBlock("cable-speed", 6, fill_cable_speed, (*_BRAKING_READS, "cable_speed_m_s")),
    ConstraintBlock("cable-accel", 12, fill_cable_accel, ("cable_accel_m_s2", "dt_s")),
    ConstraintBlock("upper-plane", 6, fill_upper_plane,
                    (*_DAMPER_READS, "min_plane_distance_m")),
    ConstraintBlock("clearance", MAX_CLEARANCE_ROWS, fill_clearance,
                    (*_DAMPER_READS, "clearance_m")),
)
"""The constraint rows, in order (the module docstring says what each keeps)."""


def _starts() -> dict[str, int]:
    out: dict[str, int] = {}
    r = 0
    for b in BLOCKS:
        out[b.name] = r
        r += b.rows
    return out


ROW_START: dict[str, int] = _starts()
"""First row of each block."""
N_ROWS = sum(b.rows for b in BLOCKS)
"""Rows of ``C``."""
ROW_BLOCK = np.array([k for k, b in enumerate(BLOCKS) for _ in range(b.rows)], dtype=np.int64)
"""Block index of each row."""
BIT_PLATFORM_SPEED = len(BLOCKS)
"""Status bit of the platform speed bounds on ξ."""
BIT_EXACT_CHECK = len(BLOCKS) + 1
"""Status bit set when the exact check shortened the step."""
STATUS_NAMES: tuple[str, ...] = (*(b.name for b in BLOCKS), "platform-speed", "exact-check")
"""Names of the status's active-constraint bits (bit ``k`` is ``STATUS_NAMES[k]``)."""

_SPANS = tuple((ROW_START[b.name], b.rows, b.fill) for b in BLOCKS)



@kernel(error_model="python")
def fill_rows(c, lower, upper, q, cmd, p):  # pragma: no cover - compiled
    """Every block of :data:`BLOCKS` into its rows of ``c``, ``lower``, ``upper`` (the
    loop is unrolled at compile time: one call per block)."""
    for span in literal_unroll(_SPANS):
        a = span[0]
        n = span[1]
        span[2](c[a:a + n], lower[a:a + n], upper[a:a + n], q, cmd, p)


@kernel(error_model="python")
def fill_objective(h, g, xi_des, xi_prev, weights, p):  # pragma: no cover - compiled
    """``H`` and ``g`` of the module docstring's objective."""
    mu = p.smoothness
    rho = p.slack
    eps = p.regularisation
    w_perp = p.direction_weight
    for i in range(N_VARS):
        g[i] = 0.0
        for j in range(N_VARS):
            h[i, j] = 0.0
    # direction of the scaled desired twist
    norm2 = 0.0
    for i in range(N_TWIST):
        norm2 += weights[i] * xi_des[i] * xi_des[i]
    norm = math.sqrt(norm2)
    for i in range(N_TWIST):
        si = math.sqrt(weights[i])
        di = si * xi_des[i] / norm if norm > 1e-12 else 0.0
        for j in range(N_TWIST):
            sj = math.sqrt(weights[j])
            dj = sj * xi_des[j] / norm if norm > 1e-12 else 0.0
            # S (w∥ d dᵀ + w⊥ (I − d dᵀ)) S with w∥ = 1
            h[i, j] = si * sj * ((1.0 - w_perp) * di * dj + (w_perp if i == j else 0.0))
        h[i, i] += mu + eps
        g[i] = -norm * si * di - mu * xi_prev[i]
        h[N_TWIST + i, N_TWIST + i] = rho


@kernel(error_model="python")
def fill_bounds(lb, ub, xi_prev, p):  # pragma: no cover - compiled
    """The platform speed limits on ξ, each braking-bounded (:func:`speed_lower`: a
    component beyond its limit comes back at the acceleration limit); ``s ≥ 0``."""
    for i in range(3):
        step = p.platform_accel_m_s2 * p.dt_s
        lb[i] = min(-p.platform_speed_m_s, xi_prev[i] + step)
        ub[i] = max(p.platform_speed_m_s, xi_prev[i] - step)
        step = p.platform_angular_accel_rad_s2 * p.dt_s
        lb[3 + i] = min(-p.platform_angular_speed_rad_s, xi_prev[3 + i] + step)
        ub[3 + i] = max(p.platform_angular_speed_rad_s, xi_prev[3 + i] - step)
    for i in range(N_TWIST, N_VARS):
        lb[i] = 0.0
        ub[i] = INF


@kernel(error_model="python")
def fill_qp(q, cmd, weights, p):  # pragma: no cover - compiled
    """The whole QP into the QP record's ``h, g, c, lower, upper`` (stacked bounds:
    the variables', then the rows')."""
    fill_objective(q.h, q.g, cmd.xi_des, cmd.xi_prev, weights, p)
    fill_rows(q.c, q.lower[N_VARS:], q.upper[N_VARS:], q, cmd, p)
    fill_bounds(q.lower[:N_VARS], q.upper[:N_VARS], cmd.xi_prev, p)


@kernel(error_model="python")
def prepare(model, settings, meas, cmd, q, ws):  # pragma: no cover - compiled
    """Everything the QP needs at the commanded pose, then :func:`fill_qp`: W, the
    static tensions and their Jacobian, the plane rows, and the tension estimates the
    limits act on: the statics, and against the upper limit, when ``q.use_cells``, the
    load cell too from the alarm level ``t_alarm_n`` on; each widened by the dynamic
    bound. Returns the :func:`tension_state` status."""
    state = tension_state(cmd.pose, model.base_points, model.platform_points, model.gravity,
                          model.masses, model.coms, model.extra, q.w_mat, q.lengths,
                          q.tensions, q.j_t, ws.statics)
    if state == STATE_OK:  # (W factored in ws.statics)
        dynamic_tension_bound(cmd.pose, model.masses, model.coms, model.inertias,
                              settings.qp.platform_accel_m_s2,
                              settings.qp.platform_angular_accel_rad_s2, ws.statics,
                              q.w_inv_m, q.t_dyn)
    plane_rows(cmd.pose, model.platform_points, model.plane_n, model.plane_d, q.attach_r,
               q.plane_dist)
    for i in range(3):
        q.plane_n[i] = model.plane_n[i]
    for i in range(6):
        # the lower limits act on the statics only: the cables' own swing while the
        # platform accelerates is inside the dynamic bound already, and fed back through
        # the load cells it sustained a 4 Hz limit cycle (a slack cable is supervision's)
        q.t_lo_est[i] = q.tensions[i]
        if q.use_cells != 0:
            q.t_hi_est[i] = max(q.tensions[i], meas.t_meas[i] + settings.qp.t_hi_n
                                - settings.qp.t_alarm_n)
        else:
            q.t_hi_est[i] = q.tensions[i]
        # the limits hold for every acceleration within the platform's limits
        q.t_lo_est[i] -= q.t_dyn[i]
        q.t_hi_est[i] += q.t_dyn[i]
    fill_qp(q, cmd, settings.weights, settings.qp)
    return state


QP_OK = 0
QP_SINGULAR = 1
QP_FAILED = 2


@kernel(error_model="python")
def active_from_set(iws, n_vars):  # pragma: no cover - compiled
    """Status bits of the constraints in the compiled solver's final active set
    (:func:`~robocrane.control.dualqp.gi_solve`'s ``iws``)."""
    mask = 0
    for a in range(iws[0]):
        j = abs(iws[2 + a]) - 1
        if j < N_TWIST:
            mask |= 1 << BIT_PLATFORM_SPEED
        elif j >= n_vars:
            mask |= 1 << ROW_BLOCK[j - n_vars]
    return mask


@kernel(error_model="python")
def active_by_tolerance(c, lower, upper, x, tol):  # pragma: no cover - compiled
    """Status bits of the rows and twist bounds within ``tol`` (relative) of a bound at
    ``x``: for solvers without an active set of their own."""
    n = x.shape[0]
    mask = 0
    for k in range(n + c.shape[0]):
        if k < n:
            if k >= N_TWIST:
                continue
            v = x[k]
        else:
            v = 0.0
            for j in range(n):
                v += c[k - n, j] * x[j]
        lo = lower[k]
        hi = upper[k]
        if (lo > -INF and v - lo <= tol * (1.0 + abs(lo))) or (
                hi < INF and hi - v <= tol * (1.0 + abs(hi))):
            mask |= 1 << (BIT_PLATFORM_SPEED if k < n else ROW_BLOCK[k - n])
    return mask


@kernel(error_model="python")
def solve_compiled(model, settings, meas, cmd, q, ws):  # pragma: no cover - compiled
    """:func:`prepare` and the compiled dual active-set solve in one call.

    On success the solution lands in ``q.x``, its twist part in ``cmd.xi`` and the
    active constraints' status bits in ``q.active``; otherwise ``q.x`` keeps the last
    solution and ``cmd.xi`` is zero. Returns ``QP_OK``, ``QP_SINGULAR`` (no statics at
    the commanded pose) or ``QP_FAILED``.
    """
    state = prepare(model, settings, meas, cmd, q, ws)
    q.active = 0
    for i in range(N_TWIST):
        cmd.xi[i] = 0.0
    if state != STATE_OK:
        return QP_SINGULAR
    status, _iters = gi_solve(q.h, q.g, q.c, q.lower, q.upper, q.scratch, ws.gi, ws.gi_int,
                              settings.gi)
    if status != GI_OK:
        return QP_FAILED
    for i in range(N_VARS):
        if not math.isfinite(q.scratch[i]):
            return QP_FAILED
    for i in range(N_VARS):
        q.x[i] = q.scratch[i]
    for i in range(N_TWIST):
        cmd.xi[i] = q.x[i]
    q.active = active_from_set(ws.gi_int, N_VARS)
    return QP_OK


@kernel(error_model="python")
def qp_stage(state):  # pragma: no cover - compiled
    """:func:`solve_compiled` on the packed state (the ``gi`` solver)."""
    s = state[0]
    return solve_compiled(s.model, s.settings, s.meas, s.cmd, s.qp, s.ws)


@kernel(error_model="python")
def prepare_stage(state):  # pragma: no cover - compiled
    """:func:`prepare` on the packed state (for solvers called from Python)."""
    s = state[0]
    return prepare(s.model, s.settings, s.meas, s.cmd, s.qp, s.ws)


# -- the readable reference -----------------------------------------------------------
@dataclass(frozen=True)
class QPInputs:
    """What the QP is built from, as plain arrays (a copy of one cycle's inputs).

    Attributes:
        w_mat: (6, 6) W at the commanded pose; j_t: (6, 6) the tension Jacobian.
        t_lo_est, t_hi_est: (6,) tension estimates the lower / upper limits act on [N].
        attach_r: (6, 3) ``R·b_i``; plane_n: (3,) the upper plane's normal;
        plane_dist: (6,) attachment points' distances below it [m].
        xi_des, xi_prev: (6,) desired and previous twist; lspeed_prev: (6,) previous
        commanded cable speeds [m/s]; clear_grad: (k, 6), clear_d: (k,) the close pairs.
        weights: (6,) tracking weights; params: parameter name → value (:data:`PARAMS`).
    """

    w_mat: FloatArray
    j_t: FloatArray
    t_lo_est: FloatArray
    t_hi_est: FloatArray
    attach_r: FloatArray
    plane_n: FloatArray
    plane_dist: FloatArray
    xi_des: FloatArray
    xi_prev: FloatArray
    lspeed_prev: FloatArray
    clear_grad: FloatArray
    clear_d: FloatArray
    weights: FloatArray
    params: dict[str, float]


def reference_qp(inp: QPInputs) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray,
                                          FloatArray]:
    """``(H, g, C, lower, upper)`` of the module docstring in plain numpy (stacked bounds:
    the variables first, then the rows of C; absent bounds are ±:data:`INF`)."""
    p = inp.params
    dt, gamma = p["dt_s"], p["damper_gain"]
    n = N_VARS
    s_mat = np.diag(np.sqrt(inp.weights))
    y_des = s_mat @ inp.xi_des
    norm = float(np.linalg.norm(y_des))
    d = y_des / norm if norm > 1e-12 else np.zeros(6)
    w_perp = p["direction_weight"]
    proj = np.outer(d, d)
    h = np.zeros((n, n))
    g = np.zeros(n)
    # ½ (dᵀy − |y_des|)² + ½ w⊥ ‖(I − d dᵀ) y‖²  with y = S ξ
    h[:6, :6] = s_mat @ (proj + w_perp * (np.eye(6) - proj)) @ s_mat
    h[:6, :6] += (p["smoothness"] + p["regularisation"]) * np.eye(6)
    g[:6] = -norm * (s_mat @ d) - p["smoothness"] * inp.xi_prev
    h[6:, 6:] = p["slack"] * np.eye(6)
    rows_c: list[FloatArray] = []
    rows_l: list[FloatArray] = []
    rows_u: list[FloatArray] = []

    def block(c6: FloatArray, lo: FloatArray, hi: FloatArray,
              slack: FloatArray | None = None) -> None:
        c = np.zeros((len(c6), n))
        c[:, :6] = c6
        if slack is not None:
            c[:, 6:] = slack
        rows_c.append(c)
        rows_l.append(lo)
        rows_u.append(hi)

    acc = np.array([p["platform_accel_m_s2"]] * 3 + [p["platform_angular_accel_rad_s2"]] * 3)

    # the share of ξ_prev shed in one cycle braking along the path at the limits
    share = float(min(1.0, np.min(dt * acc / np.maximum(np.abs(inp.xi_prev), 1e-300))))

    def braking(rows: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Each damper row's rate with ξ_prev and its change in a cycle braking along
        the path at the limits."""
        rate = rows @ inp.xi_prev
        return rate, share * np.abs(rate)

    def lower_of(rows: FloatArray, lo: FloatArray) -> FloatArray:
        rate, step = braking(rows)
        return np.minimum(np.minimum(gamma * lo, 0.0), rate + step)

    def upper_of(rows: FloatArray, hi: FloatArray) -> FloatArray:
        rate, step = braking(rows)
        return np.maximum(np.maximum(gamma * hi, 0.0), rate - step)

    lspeed = -inp.w_mat.T  # L̇ = −Wᵀ ξ
    jt = dt * inp.j_t
    block(jt, lower_of(jt, p["t_lo_n"] - inp.t_lo_est), upper_of(jt, p["t_hi_n"] - inp.t_hi_est))
    v_max = p["cable_speed_m_s"]
    rate, step = braking(lspeed)
    block(lspeed, np.minimum(-v_max, rate + step), np.maximum(v_max, rate - step))
    da = p["cable_accel_m_s2"] * dt
    block(lspeed, inp.lspeed_prev - da, np.full(6, INF), np.eye(6))
    block(lspeed, np.full(6, -INF), inp.lspeed_prev + da, -np.eye(6))
    normal = np.tile(inp.plane_n, (6, 1))
    plane = dt * np.hstack([normal, np.cross(inp.attach_r, normal)])
    block(plane, lower_of(plane, p["min_plane_distance_m"] - inp.plane_dist), np.full(6, INF))
    k = len(inp.clear_d)
    clear = np.zeros((MAX_CLEARANCE_ROWS, 6))
    clear[:k] = dt * inp.clear_grad
    lo = np.full(MAX_CLEARANCE_ROWS, -INF)
    lo[:k] = lower_of(clear[:k], p["clearance_m"] - inp.clear_d)
    block(clear, lo, np.full(MAX_CLEARANCE_ROWS, INF))
    c_mat = np.vstack(rows_c)
    v_plat, w_plat = p["platform_speed_m_s"], p["platform_angular_speed_rad_s"]
    limit = np.concatenate([np.full(3, v_plat), np.full(3, w_plat)])
    step = dt * acc[:N_TWIST]
    lb = np.concatenate([np.minimum(-limit, inp.xi_prev + step), np.zeros(6)])
    ub = np.concatenate([np.maximum(limit, inp.xi_prev - step), np.full(6, INF)])
    lower = np.concatenate([lb, *rows_l])
    upper = np.concatenate([ub, *rows_u])
    return h, g, c_mat, lower, upper


def as_problem(h: FloatArray, g: FloatArray, c: FloatArray, lower: FloatArray,
               upper: FloatArray) -> Any:
    """A stacked-bound QP (``lower ≤ [x; C x] ≤ upper``) as a ``qpsolvers.Problem``
    (``G x ≤ h`` from the finite row bounds, ``lb ≤ x ≤ ub``), for any backend."""
    import qpsolvers

    n = h.shape[0]
    lo, hi = lower[n:], upper[n:]
    fin_hi, fin_lo = hi < INF, lo > -INF
    big_g = np.vstack([c[fin_hi], -c[fin_lo]])
    big_h = np.concatenate([hi[fin_hi], -lo[fin_lo]])
    return qpsolvers.Problem(P=h.copy(), q=g.copy(), G=big_g, h=big_h, lb=lower[:n].copy(),
                             ub=np.minimum(upper[:n], 1e9))


def reference_problem(inp: QPInputs) -> Any:
    """:func:`reference_qp` as a ``qpsolvers.Problem``."""
    return as_problem(*reference_qp(inp))


class TwistQP:
    """The per-cycle QP: the QP record's arrays, rewritten in place, one persistent solver.

    Args:
        solver: a persistent solver (:mod:`robocrane.control.solvers`).
        q: the QP record (a ``numpy.void`` of the state's ``qp`` field, or any record
            of that dtype) whose ``h, g, c, lower, upper, x`` it uses.
    """

    def __init__(self, solver: QPSolver, q: Any) -> None:
        self.solver = solver
        self.record = q
        self.h, self.g, self.c = q["h"], q["g"], q["c"]
        self.lower, self.upper = q["lower"], q["upper"]
        self.h[:] = np.eye(N_VARS)
        self.g[:] = 0.0
        self.c[:] = 0.0
        self.lower[:] = -INF
        self.upper[:] = INF
        self.lower[:N_TWIST], self.upper[:N_TWIST] = -1.0, 1.0
        self.lower[N_TWIST:N_VARS] = 0.0
        self.solver.setup(self.h, self.g, self.c, self.lower, self.upper)
        self.x = q["x"]

    def solve(self) -> int:
        """Solve the data currently in the arrays; returns the solver status (0 = solved)."""
        status = self.solver.solve(self.h, self.g, self.c, self.lower, self.upper)
        if status == STATUS_OK:
            self.x[:] = self.solver.x
        return status

    def active_bits(self, tol: float = 1e-7) -> int:
        """Status bits of the constraints active at the current solution (by tolerance)."""
        return int(active_by_tolerance(self.c, self.lower, self.upper, self.x, tol))

    def inputs(self, cmd: Any, weights: FloatArray, params: Any) -> QPInputs:
        """A copy of the current cycle's inputs (``cmd``: the command record, ``params``:
        the parameter record), for :func:`reference_qp`."""
        q = self.record
        k = int(q["n_clear"])
        return QPInputs(
            w_mat=np.array(q["w_mat"]), j_t=np.array(q["j_t"]),
            t_lo_est=np.array(q["t_lo_est"]), t_hi_est=np.array(q["t_hi_est"]),
            attach_r=np.array(q["attach_r"]), plane_n=np.array(q["plane_n"]),
            plane_dist=np.array(q["plane_dist"]), xi_des=np.array(cmd["xi_des"]),
            xi_prev=np.array(cmd["xi_prev"]), lspeed_prev=np.array(cmd["lspeed_prev"]),
            clear_grad=np.array(q["clear_grad"][:k]), clear_d=np.array(q["clear_d"][:k]),
            weights=np.array(weights),
            params={name: float(params[name]) for name in (QP_PARAMS.names or ())})

    def as_problem(self, cmd: Any, weights: FloatArray, params: Any) -> Any:
        """The reference QP (:func:`reference_qp`, built in numpy from the current
        inputs, not from the compiled fill) as a ``qpsolvers.Problem``."""
        return reference_problem(self.inputs(cmd, weights, params))

    def compiled_problem(self) -> Any:
        """The arrays the compiled fill wrote, as a ``qpsolvers.Problem``."""
        return as_problem(self.h, self.g, self.c, self.lower, self.upper)


__all__ = [
    "BLOCKS", "MAX_CLEARANCE_ROWS", "N_ROWS", "N_VARS", "PARAMS", "QP_FAILED", "QP_OK",
    "QP_PARAMS", "QP_SINGULAR", "ROW_START", "STATUS_NAMES", "ConstraintBlock", "QPInputs",
    "QPParam", "TwistQP", "as_problem", "reference_problem", "reference_qp",
]
