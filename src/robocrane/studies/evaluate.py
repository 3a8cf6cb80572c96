"""The batched evaluator: tensions and feasibility of N poses at once.

:func:`evaluate` is the single-pose statics of :mod:`robocrane.statics`
(``t = −W⁻¹·w_ext``, limits, upper-plane distance, regular W) for a whole
batch, through the compiled kernel of :mod:`robocrane.studies._kernel`.

What is reported about the conditioning of W: every pose gets
``cond_bound``, a certified upper bound ``F⁶/|det W| ≥ cond₂(W)`` that costs
nothing extra. A pose whose bound exceeds :data:`SCREEN` (or whose elimination
met a vanishing pivot) is decided with the exact 2-norm condition number
(``numpy.linalg.cond``) against :data:`robocrane.statics.SINGULAR_CONDITION`,
exactly as :func:`robocrane.statics.feasibility` decides it; singular poses are
flagged infeasible with NaN tensions instead of garbage. ``exact_condition=True``
computes the exact condition number of every pose (slow: an SVD per pose).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robocrane.errors import RobocraneError
from robocrane.poses import poses_from_xyzrpy
from robocrane.statics import SINGULAR_CONDITION
from robocrane.studies import _kernel as K
from robocrane.studies import _paired

if TYPE_CHECKING:
    from robocrane.crane import Crane

FloatArray = NDArray[np.float64]

SCREEN = 1e10
"""``cond_bound`` above which the exact condition number decides (100× below the limit)."""

SLACK = K.SLACK
OVERLOADED = K.OVERLOADED
TOO_CLOSE = K.TOO_CLOSE
SINGULAR = K.SINGULAR
NOT_FINITE = 64
"""A tension (or the plane distance) came out NaN or infinite — a load the arithmetic
cannot represent: never feasible (NaN compares false with both limits, so the kernel
alone would call it feasible)."""
STATUS_BITS = {"slack": SLACK, "overloaded": OVERLOADED, "too_close": TOO_CLOSE,
               "singular": SINGULAR, "not_finite": NOT_FINITE}
"""The bits of :attr:`BatchResult.status` (0 = feasible)."""


def load_of(
    crane: Crane, payload_mass: float | None = 0.0, payload_com: ArrayLike | None = None
) -> tuple[float, FloatArray]:
    """Total mass [kg] and first moment ``Σ m·c`` in {P} [kg·m] of platform + payload.

    ``payload_mass=None`` takes the model's default payload (as the statics do).
    """
    if payload_mass is None:
        m_l = crane.payload.mass_kg
        c_l = crane.payload.com_m if payload_com is None else np.asarray(payload_com, float)
    else:
        m_l = float(payload_mass)
        c_l = np.zeros(3) if payload_com is None else np.asarray(payload_com, dtype=np.float64)
    if not np.isfinite(m_l) or m_l < 0.0:
        raise RobocraneError(f"payload mass must be finite and not negative, got {m_l}")
    if c_l.shape != (3,) or not np.all(np.isfinite(c_l)):
        raise RobocraneError(f"payload centre of mass must be 3 finite numbers, got {c_l}")
    m_p = crane.platform.mass_kg
    return m_p + m_l, m_p * crane.platform.com_m + m_l * c_l


def pack(
    crane: Crane,
    payload_mass: float | None = 0.0,
    payload_com: ArrayLike | None = None,
    wrench: ArrayLike | None = None,
) -> FloatArray:
    """The kernel's constants vector (layout ``_kernel.C_*``) for a crane and a load.

    Args:
        crane: the model.
        payload_mass: payload [kg] (``None``: the model's default payload).
        payload_com: payload centre of mass in {P} [m].
        wrench: extra wrench ``(f, m)`` on the platform about its origin, in {B} [N, N·m].
    """
    c = np.zeros(K.N_CONSTS)
    c[K.C_BASE:K.C_BASE + 18] = crane.base_points.ravel()
    c[K.C_PLAT:K.C_PLAT + 18] = crane.platform_points.ravel()
    normal, offset = crane.upper_plane()
    c[K.C_PLANE:K.C_PLANE + 3] = normal
    c[K.C_PLANE + 3] = offset
    c[K.C_GRAV:K.C_GRAV + 3] = crane.gravity
    mass, moment = load_of(crane, payload_mass, payload_com)
    c[K.C_MASS] = mass
    c[K.C_MOMENT:K.C_MOMENT + 3] = moment
    if wrench is not None:
        w = np.asarray(wrench, dtype=np.float64)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise RobocraneError(f"wrench must be 6 finite numbers (f, m), got {w}")
        c[K.C_WRENCH:K.C_WRENCH + 6] = w
    c[K.C_TMIN] = crane.cables.t_min_n
    c[K.C_TMAX] = crane.cables.t_max_n
    c[K.C_DMIN] = crane.safety.min_plane_distance_m
    c[K.C_BOUND] = (6.0 + float(np.sum(crane.platform_points**2))) ** 3
    c[K.C_SCREEN] = SCREEN
    b = crane.platform_points
    e, g = b[2] - b[0], b[4] - b[0]
    nu = float(np.linalg.norm(np.cross(e, g)))
    paired = (np.array_equal(b[0], b[1]) and np.array_equal(b[2], b[3])
              and np.array_equal(b[4], b[5]) and nu > 1e-9 * float(np.sum(b**2)))
    if paired:
        c[K.C_PAIRED] = 1.0
        c[K.C_NU] = nu
        c[K.C_DET_T] = nu**4 * float(e @ e)
    return c


def _kernel_pass(consts: FloatArray, poses: FloatArray, out: FloatArray) -> None:
    """Fill ``out`` by the closed form (paired geometry) or the general elimination."""
    flat = poses if poses.ndim == 2 else poses.reshape(poses.shape[0], 16)
    if consts[K.C_PAIRED] == 1.0:
        _paired.paired_poses(flat, consts, out)
        idx = np.flatnonzero(out[K.F_STATUS] >= K.FALLBACK)
        if idx.size:
            sub = np.empty((K.N_FIELDS, idx.size))
            K.evaluate_poses(np.ascontiguousarray(flat[idx]), general(consts), sub)
            out[:, idx] = sub
    else:
        K.evaluate_poses(flat, consts, out)


def general(consts: FloatArray) -> FloatArray:
    """The same constants with the closed form switched off (general elimination)."""
    c = consts.copy()
    c[K.C_PAIRED] = 0.0
    return c


def as_pose_batch(poses: ArrayLike) -> FloatArray:
    """Validate a batch of poses: ``(N, 6)`` xyzrpy [m, rad] or ``(N, 4, 4)`` matrices."""
    # writable too: numba compiles read-only arrays (e.g. ``crane.home``) separately
    a = np.require(poses, dtype=np.float64, requirements=["C", "W"])
    if a.ndim == 1 and a.shape == (6,):
        a = a[None]
    elif a.ndim == 2 and a.shape == (4, 4):
        a = a[None]
    if not ((a.ndim == 2 and a.shape[1] == 6) or (a.ndim == 3 and a.shape[1:] == (4, 4))):
        raise RobocraneError(f"poses must be (N, 6) xyzrpy or (N, 4, 4), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise RobocraneError("poses contain NaN or infinity")
    return a


def structure_matrices(consts: FloatArray, poses: FloatArray) -> FloatArray:
    """W (N, 6, 6) from the packed constants, in numpy (for the exact checks)."""
    t = poses_from_xyzrpy(poses) if poses.ndim == 2 else poses
    a = consts[K.C_BASE:K.C_BASE + 18].reshape(6, 3)
    b = consts[K.C_PLAT:K.C_PLAT + 18].reshape(6, 3)
    r = np.einsum("nij,cj->nci", t[:, :3, :3], b)  # R·b_i, (N, 6, 3)
    ell = a[None] - (t[:, None, :3, 3] + r)
    u = ell / np.linalg.norm(ell, axis=2, keepdims=True)
    w = np.empty((t.shape[0], 6, 6))
    w[:, :3, :] = u.transpose(0, 2, 1)
    w[:, 3:, :] = np.cross(r, u).transpose(0, 2, 1)
    return w


def exact_condition_of(consts: FloatArray, poses: FloatArray) -> FloatArray:
    """``cond₂(W)`` per pose (∞ where W has a zero-length cable or is singular)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        w = structure_matrices(consts, poses)
    good = np.all(np.isfinite(w), axis=(1, 2))
    cond = np.full(w.shape[0], np.inf)
    if good.any():
        cond[good] = np.linalg.cond(w[good])
    return cond


def evaluate_raw(
    consts: FloatArray, poses: FloatArray, out: FloatArray | None = None
) -> FloatArray:
    """Run the kernel and settle the suspect poses exactly; returns ``(N_FIELDS, N)``.

    ``poses`` must already be validated (:func:`as_pose_batch`). The SUSPECT bit is
    cleared; singular poses get NaN tensions, margin −∞ and only the SINGULAR (and
    TOO_CLOSE) bits, as :func:`robocrane.statics.feasibility` reports them. ``out``
    (C-contiguous ``(N_FIELDS, N)`` float64) is reused when given: fresh memory
    costs a page fault per 4 KiB on first write, as much as the kernel itself.
    """
    if out is None:
        out = np.empty((K.N_FIELDS, poses.shape[0]))
    if poses.shape[0] == 0:
        return out
    _kernel_pass(consts, poses, out)
    status = out[K.F_STATUS]
    idx = np.flatnonzero(status >= K.SUSPECT)
    if idx.size:
        cond = exact_condition_of(consts, poses[idx])
        kernel_singular = (status[idx].astype(np.int64) & K.SINGULAR) != 0
        singular = ~np.isfinite(cond) | (cond > SINGULAR_CONDITION) | kernel_singular
        s = idx[singular]
        out[K.F_TENSIONS:K.F_TENSIONS + 6, s] = np.nan
        out[K.F_MIN_MARGIN, s] = -np.inf
        out[K.F_LIMITING, s] = 0.0
        out[K.F_MAX_TENSION, s] = np.nan
        out[K.F_COND_BOUND, s] = np.inf
        close = (status[s].astype(np.int64) & K.TOO_CLOSE) != 0
        status[s] = K.SINGULAR + K.TOO_CLOSE * close
        ok = idx[~singular]
        status[ok] -= K.SUSPECT
    _flag_not_finite(out)
    return out


def _flag_not_finite(out: FloatArray) -> None:
    """Mark poses whose tensions or plane distance are not finite (other than the
    singular ones, whose NaN tensions are their report) :data:`NOT_FINITE`."""
    tens = out[K.F_TENSIONS:K.F_TENSIONS + 6]
    status = out[K.F_STATUS]
    singular = (status.astype(np.int64) & K.SINGULAR) != 0
    bad = ~(np.all(np.isfinite(tens), axis=0) & np.isfinite(out[K.F_PLANE])) & ~singular
    if bad.any():
        status[bad] = status[bad].astype(np.int64) | NOT_FINITE
        out[K.F_MIN_MARGIN, bad] = -np.inf


@dataclass(frozen=True, eq=False)
class BatchResult:
    """Evaluation of N poses (see :func:`evaluate`); cables are 0-based here.

    Attributes:
        tensions: ``(N, 6)`` cable tensions [N] (NaN where W is singular).
        feasible: ``(N,)`` every tension finite and within ``[t_min, t_max]``, every
            attachment point at least the safety distance below the upper plane, W regular.
        min_margin: ``(N,)`` smallest ``min(t − t_min, t_max − t)`` [N] (−∞ if singular).
        limiting_cable: ``(N,)`` the cable with the smallest margin (first one on ties).
        min_plane_distance: ``(N,)`` least distance of an attachment point below the
            upper plane [m].
        max_tension: ``(N,)`` largest tension [N].
        cond_bound: ``(N,)`` certified upper bound on ``cond₂(W)`` (module docstring).
        status: ``(N,)`` bit set of :data:`STATUS_BITS` (0 = feasible).
        condition: ``(N,)`` exact ``cond₂(W)`` when asked for, else ``None``.
        lengths: ``(N, 6)`` cable lengths [m] when asked for, else ``None``.
        t_min_n, t_max_n: the limits used [N].
    """

    tensions: FloatArray
    feasible: NDArray[np.bool_]
    min_margin: FloatArray
    limiting_cable: NDArray[np.int64]
    min_plane_distance: FloatArray
    max_tension: FloatArray
    cond_bound: FloatArray
    status: NDArray[np.uint8]
    condition: FloatArray | None
    t_min_n: float
    t_max_n: float
    lengths: FloatArray | None = None

    def __len__(self) -> int:
        return int(self.feasible.shape[0])

    @property
    def margins(self) -> FloatArray:
        """``(N, 6)`` per-cable margins ``min(t − t_min, t_max − t)`` [N]."""
        return np.minimum(self.tensions - self.t_min_n, self.t_max_n - self.tensions)

    @classmethod
    def from_raw(
        cls, raw: FloatArray, consts: FloatArray, condition: FloatArray | None = None,
        lengths: FloatArray | None = None,
    ) -> BatchResult:
        """Wrap a settled kernel block (:func:`evaluate_raw`)."""
        status = raw[K.F_STATUS].astype(np.uint8)
        return cls(
            tensions=raw[K.F_TENSIONS:K.F_TENSIONS + 6].T,
            feasible=status == 0,
            min_margin=raw[K.F_MIN_MARGIN],
            limiting_cable=raw[K.F_LIMITING].astype(np.int64),
            min_plane_distance=raw[K.F_PLANE],
            max_tension=raw[K.F_MAX_TENSION],
            cond_bound=raw[K.F_COND_BOUND],
            status=status,
            condition=condition,
            t_min_n=float(consts[K.C_TMIN]),
            t_max_n=float(consts[K.C_TMAX]),
            lengths=lengths,
        )


def _combine(results: list[FloatArray]) -> FloatArray:
    """Fold the load cases of a wrench set into one block (worst case wins)."""
    out = results[0].copy()
    for other in results[1:]:
        worse = other[K.F_MIN_MARGIN] < out[K.F_MIN_MARGIN]
        out[K.F_MIN_MARGIN] = np.where(worse, other[K.F_MIN_MARGIN], out[K.F_MIN_MARGIN])
        out[K.F_LIMITING] = np.where(worse, other[K.F_LIMITING], out[K.F_LIMITING])
        out[K.F_MAX_TENSION] = np.fmax(out[K.F_MAX_TENSION], other[K.F_MAX_TENSION])
        bits = out[K.F_STATUS].astype(np.int64) | other[K.F_STATUS].astype(np.int64)
        out[K.F_STATUS] = bits
    return out


def evaluate(
    crane: Crane,
    poses: ArrayLike,
    payload_mass: float | None = 0.0,
    payload_com: ArrayLike = (0.0, 0.0, 0.0),
    *,
    wrench: ArrayLike | None = None,
    wrench_set: ArrayLike | None = None,
    exact_condition: bool = False,
    lengths: bool = False,
) -> BatchResult:
    """Tensions and feasibility of a batch of poses (the statics of each, at once).

    Args:
        crane: the crane model.
        poses: ``(N, 6)`` ``(x, y, z, φx, φy, φz)`` [m, rad] with ``R = Rz·Ry·Rx``, or
            ``(N, 4, 4)`` matrices ``T_BP``.
        payload_mass: payload [kg] (``None``: the model's default payload).
        payload_com: payload centre of mass in {P} [m].
        wrench: extra wrench ``(f, m)`` on the platform about its origin, in {B}
            [N, N·m], added to gravity (as :func:`robocrane.statics.feasibility`).
        wrench_set: ``(K, 6)`` further disturbance wrenches: a pose is feasible only if
            it is feasible under gravity (+ ``wrench``) alone and with each of them
            added; ``tensions`` stay those of the undisturbed case, ``min_margin``,
            ``limiting_cable``, ``max_tension`` and ``status`` are the worst over all.
        exact_condition: also compute the exact ``cond₂(W)`` of every pose.
        lengths: also return the cable lengths [m] (a second, cheap pass).

    Returns:
        A :class:`BatchResult`; ``tensions``, ``feasible``, ``min_margin`` and
        ``limiting_cable`` agree with :func:`robocrane.statics.feasibility` pose by pose.
    """
    q = as_pose_batch(poses)
    consts = pack(crane, payload_mass, payload_com, wrench)
    raw = evaluate_raw(consts, q)
    if wrench_set is not None:
        ws = np.asarray(wrench_set, dtype=np.float64)
        if ws.ndim != 2 or ws.shape[1] != 6 or not np.all(np.isfinite(ws)):
            raise RobocraneError(f"wrench_set must be (K, 6) finite wrenches, got {ws.shape}")
        cases = [raw]
        for extra in ws:
            c = consts.copy()
            c[K.C_WRENCH:K.C_WRENCH + 6] += extra
            cases.append(evaluate_raw(c, q))
        raw = _combine(cases)
        raw[K.F_TENSIONS:K.F_TENSIONS + 6] = cases[0][K.F_TENSIONS:K.F_TENSIONS + 6]
    condition = exact_condition_of(consts, q) if exact_condition else None
    cable_lengths = None
    if lengths:
        cable_lengths = np.empty((q.shape[0], 6))
        K.lengths_poses(q if q.ndim == 2 else q.reshape(q.shape[0], 16), consts, cable_lengths)
    return BatchResult.from_raw(raw, consts, condition, cable_lengths)
