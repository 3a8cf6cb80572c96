"""Kinematics of the six-leg mechanism shared by the crane and the Stewart joystick.

Symbols (README "Conventions"): exit points ``a_i`` in {B}, attachment points
``b_i`` in {P}, pose ``T = (R, p)``, ``r_i = R·b_i``, cable vector
``ℓ_i = a_i − (p + r_i)``, length ``L_i = |ℓ_i|``, unit ``u_i = ℓ_i / L_i``,
structure matrix ``W = [u_i ; r_i × u_i]`` (one column per cable), cable speeds
``L̇ = −Wᵀ·ξ`` for the twist ``ξ = (v, ω)`` in base coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robocrane import _kernels
from robocrane.errors import ForwardKinematicsError, RobocraneError

FloatArray = NDArray[np.float64]

FK_TOLERANCE_M = 1e-11
"""Default forward-kinematics tolerance on the largest cable-length error [m]."""
FK_MAX_ITERATIONS = 50


def _readonly(a: ArrayLike, shape: tuple[int, ...]) -> FloatArray:
    out = np.array(a, dtype=np.float64, order="C")
    if out.shape != shape:
        raise RobocraneError(f"expected shape {shape}, got {out.shape}")
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class ForwardKinematicsResult:
    """Outcome of :meth:`SixLegMechanism.forward_kinematics`.

    Attributes:
        pose: the platform pose ``T_BP`` (4×4).
        iterations: Newton iterations used.
        residual: largest ``|L_i(pose) − L_i|`` left [m].
    """

    pose: FloatArray
    iterations: int
    residual: float


@dataclass(frozen=True, eq=False)
class SixLegMechanism:
    """Six legs (cables or potentiometer legs) between a base and a moving platform.

    Attributes:
        base_points: ``(6, 3)`` leg ends on the base (cable exit points) in {B} [m].
        platform_points: ``(6, 3)`` leg ends on the platform in {P} [m].
        home: ``(4, 4)`` home pose ``T_BP``.
    """

    base_points: FloatArray
    platform_points: FloatArray
    home: FloatArray
    _fk_ws: FloatArray = field(init=False, repr=False)
    _fk_info: FloatArray = field(init=False, repr=False)
    _plane: tuple[FloatArray, float] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "base_points", _readonly(self.base_points, (6, 3)))
        object.__setattr__(self, "platform_points", _readonly(self.platform_points, (6, 3)))
        object.__setattr__(self, "home", _readonly(self.home, (4, 4)))
        object.__setattr__(self, "_fk_ws", np.empty(_kernels.FK_WORKSPACE))
        object.__setattr__(self, "_fk_info", np.empty(3))
        centroid = self.base_points.mean(axis=0)
        _, _, vt = np.linalg.svd(self.base_points - centroid)
        normal = np.array(vt[2])
        if normal @ (self.home[:3, 3] - centroid) < 0.0:
            normal = -normal
        normal.setflags(write=False)
        object.__setattr__(self, "_plane", (normal, float(normal @ centroid)))

    # -- inverse kinematics -------------------------------------------------
    def cable_lengths(self, pose: ArrayLike) -> FloatArray:
        """Leg lengths ``L_i = |a_i − (p + R·b_i)|`` [m].

        Args:
            pose: ``(4, 4)`` or a batch ``(N, 4, 4)``.

        Returns:
            ``(6,)`` or ``(N, 6)``.
        """
        t = np.ascontiguousarray(pose, dtype=np.float64)
        if t.shape == (4, 4):
            out = np.empty((1, 6))
            _kernels.lengths_batch(t[None], self.base_points, self.platform_points, out)
            return out[0]
        if t.ndim != 3 or t.shape[1:] != (4, 4):
            raise RobocraneError(f"pose must have shape (4, 4) or (N, 4, 4), got {t.shape}")
        out = np.empty((t.shape[0], 6))
        _kernels.lengths_batch(t, self.base_points, self.platform_points, out)
        return out

    def cable_lengths_into(self, pose: FloatArray, out: FloatArray) -> FloatArray:
        """Allocation-free lengths of one C-contiguous ``(4, 4)`` pose into ``out (6,)``."""
        _kernels.lengths_batch(pose.reshape(1, 4, 4), self.base_points, self.platform_points,
                               out.reshape(1, 6))
        return out

    def cable_vectors(self, pose: ArrayLike) -> FloatArray:
        """Cable vectors ``ℓ_i = a_i − (p + R·b_i)`` as ``(6, 3)`` rows [m] (platform → exit)."""
        t = np.asarray(pose, dtype=np.float64)
        return self.base_points - (t[:3, 3] + self.platform_points @ t[:3, :3].T)

    def attachment_points(self, pose: ArrayLike) -> FloatArray:
        """Platform attachment points ``p + R·b_i`` in {B}, ``(6, 3)`` [m]."""
        t = np.asarray(pose, dtype=np.float64)
        return t[:3, 3] + self.platform_points @ t[:3, :3].T

    def structure_matrix(self, pose: ArrayLike) -> FloatArray:
        """Structure (wrench) matrix ``W`` with columns ``(u_i, r_i × u_i)``.

        ``W·t`` is the wrench (force, moment about the platform origin, base
        coordinates) that cable tensions ``t`` exert on the platform, and
        ``L̇ = −Wᵀ·ξ``.

        Args:
            pose: ``(4, 4)`` or ``(N, 4, 4)``.

        Returns:
            ``(6, 6)`` or ``(N, 6, 6)``.
        """
        t = np.ascontiguousarray(pose, dtype=np.float64)
        if t.shape == (4, 4):
            w = np.empty((6, 6))
            _kernels.structure_into(t, self.base_points, self.platform_points, w, np.empty(6))
            return w
        if t.ndim != 3 or t.shape[1:] != (4, 4):
            raise RobocraneError(f"pose must have shape (4, 4) or (N, 4, 4), got {t.shape}")
        out = np.empty((t.shape[0], 6, 6))
        _kernels.structure_batch(t, self.base_points, self.platform_points, out)
        return out

    def cable_speeds(self, pose: ArrayLike, twist: ArrayLike) -> FloatArray:
        """Cable speeds ``L̇ = −Wᵀ·ξ`` [m/s] for the twist ``ξ = (v, ω)`` in {B}."""
        return -(self.structure_matrix(pose).T @ np.asarray(twist, dtype=np.float64))

    # -- forward kinematics -------------------------------------------------
    def forward_kinematics(
        self,
        lengths: ArrayLike,
        guess: ArrayLike | None = None,
        *,
        tol: float = FK_TOLERANCE_M,
        max_iterations: int = FK_MAX_ITERATIONS,
    ) -> ForwardKinematicsResult:
        """Pose from six leg lengths by damped Newton on SE3.

        Args:
            lengths: ``(6,)`` leg lengths [m].
            guess: starting pose (warm start, e.g. the last estimate); the home
                pose when omitted (cold start).
            tol: stop when every length matches to this [m].
            max_iterations: Newton iteration budget.

        Returns:
            A :class:`ForwardKinematicsResult`.

        Raises:
            ForwardKinematicsError: no pose within ``tol`` was found (lengths no
                pose can have, or a guess on the wrong side of a singularity);
                the exception carries the residual.
        """
        target = np.ascontiguousarray(lengths, dtype=np.float64)
        if target.shape != (6,):
            raise RobocraneError(f"lengths must have shape (6,), got {target.shape}")
        if not (math.isfinite(float(target.sum())) and float(target.min()) > 0.0):
            raise ForwardKinematicsError(np.inf, 0, "lengths must be finite and positive")
        start = self.home if guess is None else np.ascontiguousarray(guess, dtype=np.float64)
        if start.shape != (4, 4):
            raise RobocraneError(f"guess must be a (4, 4) pose, got {start.shape}")
        pose = np.empty((4, 4))
        info = self._fk_info
        _kernels.fk_newton(
            self.base_points,
            self.platform_points,
            target,
            start,
            float(tol),
            int(max_iterations),
            pose,
            info,
            self._fk_ws,
        )
        status, iterations, residual = int(info[0]), int(info[1]), float(info[2])
        if status != _kernels.FK_OK:
            reason = {
                _kernels.FK_MAX_ITER: "iteration budget exhausted",
                _kernels.FK_SINGULAR: "no step reduces the residual (singular or unreachable)",
                _kernels.FK_NOT_FINITE: "the guess gives non-finite lengths",
            }.get(status, "")
            raise ForwardKinematicsError(residual, iterations, reason)
        return ForwardKinematicsResult(pose, iterations, residual)

    def forward_kinematics_into(
        self,
        lengths: FloatArray,
        guess: FloatArray,
        pose_out: FloatArray,
        tol: float = FK_TOLERANCE_M,
        max_iterations: int = FK_MAX_ITERATIONS,
    ) -> tuple[int, int, float]:
        """Allocation-free forward kinematics for the control cycle; never raises.

        All arrays must be C-contiguous float64 of the right shapes (validated
        by the caller once, before the loop).

        Returns:
            ``(status, iterations, residual)`` where status 0 means converged.
        """
        _kernels.fk_newton(
            self.base_points,
            self.platform_points,
            lengths,
            guess,
            tol,
            max_iterations,
            pose_out,
            self._fk_info,
            self._fk_ws,
        )
        info = self._fk_info
        return int(info[0]), int(info[1]), float(info[2])

    # -- geometry -----------------------------------------------------------
    def upper_plane(self) -> tuple[FloatArray, float]:
        """The plane of the exit points: unit normal ``n`` (towards the platform at
        home) and offset ``d`` with ``n·x = d`` on the plane (least-squares fit
        when the exit points are not coplanar)."""
        return self._plane

    def plane_distances(self, pose: ArrayLike) -> FloatArray:
        """Signed distance of each attachment point below the upper plane [m].

        Positive means on the platform's side (below, for a crane); the seed's
        tension blow-up happens as this approaches zero.
        """
        n, d = self.upper_plane()
        return self.attachment_points(pose) @ n - d
