"""Statics of the crane: gravity wrench, tensions, feasibility, stiffness.

Seed eqs. (8)–(9) in matrix form: ``W·t + w_ext = 0`` with ``w_ext = (f, m)``
about the platform origin in base coordinates. Gravity of a body of mass M
with centre of mass c in {P}: ``f = M·g``, ``m = (R·c) × (M·g)``. Six cables,
six DOF: the tensions are unique, ``t = −W⁻¹·w_ext``, and a pose is
tension-feasible when ``t_min ≤ t_i ≤ t_max`` for every cable.

The stiffness matrix ``K`` is defined by ``δw = −K·δξ``, the change of the
net wrench on the platform (cables + external load) under a small twist
displacement ``δξ = (δp, δθ)``. It has three parts:

* elastic: ``W·diag(EA/λ_i)·Wᵀ`` with ``λ_i`` the unstretched length that
  carries ``t_i`` at length ``L_i`` (``λ_i = L_i·EA/(EA + t_i)``);
* geometric (cable directions turning under load):
  ``Σ t_i [[P_i/L_i, −P_i[r_i]/L_i], [[r_i]P_i/L_i, −[r_i]P_i[r_i]/L_i − [u_i][r_i]]]``
  with ``P_i = I − u_i u_iᵀ``;
* load (gravity's moment arm turning): ``[[0, 0], [0, −[f][R·c]]]`` per body.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robocrane import _kernels
from robocrane.errors import RobocraneError, SingularConfigurationError
from robocrane.poses import as_pose, skew

if TYPE_CHECKING:
    from robocrane.crane import Crane

FloatArray = NDArray[np.float64]


_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)
_ZERO6 = np.zeros(6)
_ZERO6.setflags(write=False)


@dataclass(frozen=True, eq=False)
class Load:
    """What the platform carries besides its own weight: a payload and an extra wrench.

    Attributes:
        payload_mass_kg: the payload's mass [kg].
        payload_com_m: its centre of mass in {P} [m].
        wrench: an extra external wrench ``(f, m)`` on the platform, about its origin,
            in {B} [N, N·m] (zeros when none).
    """

    payload_mass_kg: float = 0.0
    payload_com_m: FloatArray = field(default_factory=lambda: _ZERO3)
    wrench: FloatArray = field(default_factory=lambda: _ZERO6)

    @classmethod
    def of(cls, crane: Crane, payload_mass: float | None = 0.0,
           payload_com: ArrayLike | None = None, wrench: ArrayLike | None = None) -> Load:
        """A validated load; ``payload_mass=None`` is the model's default payload (with its
        centre of mass unless ``payload_com`` is given).

        Raises:
            RobocraneError: a negative or non-finite mass, centre of mass or wrench.
        """
        if payload_mass is None:
            m_l = crane.payload.mass_kg
            c_l = crane.payload.com_m if payload_com is None else np.asarray(payload_com, float)
        else:
            m_l = float(payload_mass)
            c_l = _ZERO3 if payload_com is None else np.asarray(payload_com, dtype=np.float64)
        if not (math.isfinite(m_l) and m_l >= 0.0):
            raise RobocraneError(f"payload mass must be finite and not negative, got {m_l}")
        if c_l.shape != (3,) or not math.isfinite(float(c_l.sum())):
            raise RobocraneError(f"payload centre of mass must be 3 finite numbers, got {c_l}")
        w = _ZERO6
        if wrench is not None:
            w = np.asarray(wrench, dtype=np.float64)
            if w.shape != (6,) or not np.all(np.isfinite(w)):
                raise RobocraneError(f"wrench must be 6 finite numbers (f, m), got {w}")
        return cls(m_l, c_l, w)

    def masses(self, crane: Crane) -> FloatArray:
        """``(2,)`` masses of platform and payload [kg]."""
        return np.array([crane.platform.mass_kg, self.payload_mass_kg])

    def coms(self, crane: Crane) -> FloatArray:
        """``(2, 3)`` their centres of mass in {P} [m]."""
        return np.vstack([crane.platform.com_m, self.payload_com_m])


def gravity_wrench(crane: Crane, pose: ArrayLike, load: Load) -> FloatArray:
    """Gravity wrench ``(f, m)`` on platform + payload about the platform origin, in {B}
    (the compiled :func:`robocrane._kernels.gravity_into`, which the controller uses too)."""
    w = np.empty(6)
    _kernels.gravity_into(np.ascontiguousarray(as_pose(pose)), crane.gravity,
                          load.masses(crane), load.coms(crane), w)
    return w


def external_wrench(crane: Crane, pose: ArrayLike, load: Load) -> FloatArray:
    """Gravity plus the load's extra wrench ``(f, m)`` about the platform origin, in {B}."""
    return gravity_wrench(crane, pose, load) + load.wrench


def solve_tensions(w_matrix: FloatArray, w_ext: FloatArray) -> FloatArray:
    """``t = −W⁻¹·w_ext``; raises :class:`SingularConfigurationError` when W is singular,
    and :class:`RobocraneError` when the wrench itself is not finite (an overflow of the
    load, which a singular W must not be blamed for)."""
    if not np.all(np.isfinite(w_ext)):
        raise RobocraneError(f"the external wrench {np.asarray(w_ext).tolist()} is not finite: "
                             "the load is beyond what the arithmetic represents")
    t = np.empty(6)
    ok = _kernels.solve6(
        np.ascontiguousarray(w_matrix), np.ascontiguousarray(-w_ext), t, np.empty((6, 7))
    )
    if not ok or not np.all(np.isfinite(t)):
        raise SingularConfigurationError(float(np.linalg.cond(w_matrix)))
    return t


def tensions(crane: Crane, pose: ArrayLike, load: Load) -> FloatArray:
    """The unique cable tensions at ``pose`` [N] (see :meth:`Crane.tensions`)."""
    t = as_pose(pose)
    w_ext = external_wrench(crane, t, load)
    return solve_tensions(crane.structure_matrix(t), w_ext)


@dataclass(frozen=True, eq=False)
class FeasibilityReport:
    """Tension feasibility of one pose.

    Attributes:
        tensions: ``(6,)`` [N] (NaN when W is singular).
        t_min_n, t_max_n: the model's limits [N].
        margins: ``(6,)`` distance of each tension inside its limits [N]
            (``min(t − t_min, t_max − t)``; negative = violated).
        min_margin: the smallest margin [N]; ``limiting_cable`` is its index (0-based).
        slack: cables below ``t_min`` as ``(index, deficit [N])``.
        overloaded: cables above ``t_max`` as ``(index, excess [N])``.
        plane_distances: ``(6,)`` distance of each attachment point below the upper plane [m].
        min_plane_distance_m: the model's safety distance [m]; ``too_close`` lists the
            attachment points (0-based) nearer than that.
        condition: condition number of W.
        feasible: every tension within limits, every point far enough below the plane, W regular.
    """

    tensions: FloatArray
    t_min_n: float
    t_max_n: float
    margins: FloatArray
    min_margin: float
    limiting_cable: int
    slack: tuple[tuple[int, float], ...]
    overloaded: tuple[tuple[int, float], ...]
    plane_distances: FloatArray
    min_plane_distance_m: float
    too_close: tuple[int, ...]
    condition: float
    feasible: bool

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form; cables are numbered 1..6 as in user-facing text."""
        return {
            "feasible": self.feasible,
            "tensions_n": self.tensions.tolist(),
            "t_min_n": self.t_min_n,
            "t_max_n": self.t_max_n,
            "margins_n": self.margins.tolist(),
            "min_margin_n": self.min_margin,
            "limiting_cable": self.limiting_cable + 1,
            "slack": [{"cable": i + 1, "deficit_n": d} for i, d in self.slack],
            "overloaded": [{"cable": i + 1, "excess_n": e} for i, e in self.overloaded],
            "plane_distances_m": self.plane_distances.tolist(),
            "min_plane_distance_m": self.min_plane_distance_m,
            "too_close": [i + 1 for i in self.too_close],
            "condition": self.condition,
        }

    def problems(self) -> list[str]:
        """Human-readable list of what makes the pose infeasible (empty when feasible)."""
        out = [f"cable {i + 1} below t_min by {d:.1f} N" for i, d in self.slack]
        out += [f"cable {i + 1} above t_max by {e:.1f} N" for i, e in self.overloaded]
        out += [
            f"attachment point {i + 1} only {self.plane_distances[i]:.3f} m below the upper "
            f"plane (minimum {self.min_plane_distance_m:.3f} m)"
            for i in self.too_close
        ]
        if not np.isfinite(self.condition):
            out.append("structure matrix is singular")
        elif not np.all(np.isfinite(self.tensions)):
            out.append("the tensions are not finite (a load beyond what the arithmetic "
                       "represents)")
        return out


SINGULAR_CONDITION = 1e12
"""Condition number of W above which the tensions are reported as meaningless."""


def feasibility(crane: Crane, pose: ArrayLike, load: Load) -> FeasibilityReport:
    """Check a pose against the tension limits and the upper-plane safety distance."""
    t = as_pose(pose)
    w_matrix = crane.structure_matrix(t)
    cond = float(np.linalg.cond(w_matrix))
    w_ext = external_wrench(crane, t, load)
    if not np.isfinite(cond) or cond > SINGULAR_CONDITION:
        tens = np.full(6, np.nan)
        cond = np.inf
    elif not np.all(np.isfinite(w_ext)):
        tens = np.full(6, np.nan)  # (reported as not finite, never as feasible)
    else:
        try:
            tens = solve_tensions(w_matrix, w_ext)
        except SingularConfigurationError:  # an overflow in the solve of a regular W
            tens = np.full(6, np.nan)
    lo, hi = crane.cables.t_min_n, crane.cables.t_max_n
    margins = np.minimum(tens - lo, hi - tens)
    if np.all(np.isnan(margins)):
        limiting, min_margin = 0, -np.inf
    else:
        limiting = int(np.nanargmin(margins))
        min_margin = float(margins[limiting])
    slack = tuple((i, float(lo - x)) for i, x in enumerate(tens) if x < lo)
    over = tuple((i, float(x - hi)) for i, x in enumerate(tens) if x > hi)
    dist = crane.plane_distances(t)
    dmin = crane.safety.min_plane_distance_m
    close = tuple(int(i) for i in np.flatnonzero(dist < dmin))
    # a NaN tension compares false with both limits: without this a load the arithmetic
    # cannot represent would pass as feasible
    finite = bool(np.all(np.isfinite(tens)) and np.all(np.isfinite(dist)))
    if not finite:
        min_margin = -np.inf
    ok = np.isfinite(cond) and finite and not slack and not over and not close
    return FeasibilityReport(
        tensions=tens,
        t_min_n=lo,
        t_max_n=hi,
        margins=margins,
        min_margin=min_margin,
        limiting_cable=limiting,
        slack=slack,
        overloaded=over,
        plane_distances=dist,
        min_plane_distance_m=dmin,
        too_close=close,
        condition=cond,
        feasible=bool(ok),
    )


def load_stiffness(crane: Crane, pose: ArrayLike, load: Load) -> FloatArray:
    """``K_load = −∂w_gravity/∂ξ``: gravity's moment arm turning with the platform (6×6)."""
    rot = as_pose(pose)[:3, :3]
    k = np.zeros((6, 6))
    for mass, com in zip(load.masses(crane), load.coms(crane), strict=True):
        k[3:, 3:] -= skew(mass * crane.gravity) @ skew(rot @ com)
    return k


def geometric_stiffness(crane: Crane, pose: ArrayLike, tensions: ArrayLike) -> FloatArray:
    """``K_geo = −∂(W·t)/∂ξ`` at fixed tensions: the cables' directions turning (6×6)."""
    out = np.empty((6, 6))
    _kernels.geometric_stiffness_into(
        np.ascontiguousarray(as_pose(pose)), crane.base_points, crane.platform_points,
        np.ascontiguousarray(tensions, dtype=np.float64), out,
    )
    return out


def tension_jacobian(crane: Crane, pose: ArrayLike, load: Load) -> tuple[FloatArray, FloatArray]:
    """Static tensions and their derivative along a twist displacement.

    Differentiating ``W·t + w = 0``: ``W·δt = (K_geo + K_load)·δξ``, so
    ``∂t/∂ξ = W⁻¹·(K_geo + K_load)`` (rigid cables: the unique statics
    tensions follow the pose). The controller uses it to linearise the tension
    limits at the next pose.

    Returns:
        ``(t (6,), J_t (6, 6))`` with ``t(T ⊕ δξ) ≈ t + J_t·δξ``.
    """
    t_pose = as_pose(pose)
    w_matrix = crane.structure_matrix(t_pose)
    w_ext = external_wrench(crane, t_pose, load)
    tens = solve_tensions(w_matrix, w_ext)
    k = geometric_stiffness(crane, t_pose, tens) + load_stiffness(crane, t_pose, load)
    jac = np.asarray(np.linalg.solve(w_matrix, k), dtype=np.float64)
    return tens, jac


def stiffness_matrix(crane: Crane, pose: ArrayLike, load: Load) -> FloatArray:
    """Platform stiffness ``K`` (6×6): elastic + geometric + load terms (module docstring).

    ``δw = −K·δξ`` for a small displacement ``δξ = (δp, δθ)`` in {B} about the
    platform origin, with the cables' unstretched lengths held fixed.
    """
    t = as_pose(pose)
    w_matrix = crane.structure_matrix(t)
    w_ext = external_wrench(crane, t, load)
    tens = solve_tensions(w_matrix, w_ext)
    lengths = crane.cable_lengths(t)
    ea = crane.cables.ea_n
    k_axial = (ea + tens) / lengths  # EA / λ with λ = L·EA/(EA + t)
    k_elastic = (w_matrix * k_axial) @ w_matrix.T
    return k_elastic + geometric_stiffness(crane, t, tens) + load_stiffness(crane, t, load)
