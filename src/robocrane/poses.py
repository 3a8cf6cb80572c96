"""Poses, rotations and the seed's command-frame compositions.

Conventions (README "Conventions", shared DESIGN §3):

* a pose is a homogeneous 4×4 ``T_BP`` mapping platform coordinates to base
  coordinates; batches are ``(N, 4, 4)``;
* the compact form is ``(x, y, z, φx, φy, φz)`` with ``R = Rz(φz)·Ry(φy)·Rx(φx)``
  — the seed's rotation sequence (first φx about X, then φy about Y, then φz
  about Z), equal to pinocchio's ``rpy.rpyToMatrix``;
* the seed's printed matrix (4) has a misprint in row 1, column 3: it reads
  ``cosφz·sinφy·cosφx + sinφz·cosφx`` but must read
  ``cosφz·sinφy·cosφx + sinφz·sinφx``; this module computes the correct one;
* a twist is ``ξ = (v, ω)``: velocity of the platform origin, then angular
  velocity, both in base coordinates. A pose advanced by a twist over ``dt`` is
  ``p⁺ = p + v·dt``, ``R⁺ = exp([ω]·dt)·R`` (:func:`integrate_twist`).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robocrane.errors import RobocraneError

FloatArray = NDArray[np.float64]

CommandFrame = Literal["base", "platform", "tool", "base-aligned"]
"""The frames an operator increment can be expressed in (seed Appendix).

* ``base``: ``T⁺ = ΔT·T`` — translations along and rotations about the base axes,
  through the base origin (the seed's default);
* ``platform``: ``T⁺ = T·ΔT`` — about the platform axes, through the platform origin;
* ``tool``: ``T⁺ = T·X·ΔT·X⁻¹`` — about the axes of tool frame X, through its origin;
* ``base-aligned``: base-parallel axes through the tool point of X (rotations
  keep the tool point fixed, directions are the base's).
"""

COMMAND_FRAMES: tuple[CommandFrame, ...] = ("base", "platform", "tool", "base-aligned")


def rotation_from_rpy(rx: float, ry: float, rz: float) -> FloatArray:
    """Rotation matrix ``Rz(rz)·Ry(ry)·Rx(rx)`` (the seed's sequence) [rad]."""
    cx, sx = math.cos(rx), math.sin(rx)
    cy, sy = math.cos(ry), math.sin(ry)
    cz, sz = math.cos(rz), math.sin(rz)
    return np.array(
        [
            [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
            [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
            [-sy, cy * sx, cy * cx],
        ]
    )


def rotations_from_rpy(rpy: ArrayLike) -> FloatArray:
    """Batch of :func:`rotation_from_rpy`: ``(N, 3)`` angles → ``(N, 3, 3)``."""
    a = np.asarray(rpy, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise RobocraneError(f"rpy batch must have shape (N, 3), got {a.shape}")
    cx, sx = np.cos(a[:, 0]), np.sin(a[:, 0])
    cy, sy = np.cos(a[:, 1]), np.sin(a[:, 1])
    cz, sz = np.cos(a[:, 2]), np.sin(a[:, 2])
    out = np.empty((a.shape[0], 3, 3))
    out[:, 0, 0] = cz * cy
    out[:, 0, 1] = cz * sy * sx - sz * cx
    out[:, 0, 2] = cz * sy * cx + sz * sx
    out[:, 1, 0] = sz * cy
    out[:, 1, 1] = sz * sy * sx + cz * cx
    out[:, 1, 2] = sz * sy * cx - cz * sx
    out[:, 2, 0] = -sy
    out[:, 2, 1] = cy * sx
    out[:, 2, 2] = cy * cx
    return out


def rpy_from_rotation(rotation: ArrayLike) -> tuple[float, float, float]:
    """Inverse of :func:`rotation_from_rpy`, with ``φy ∈ [-π/2, π/2]`` [rad]."""
    r = np.asarray(rotation, dtype=np.float64)
    ry = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
    if abs(math.cos(ry)) < 1e-12:  # gimbal lock: put everything in rz
        rx = 0.0
        rz = math.atan2(-r[0, 1], r[1, 1])
    else:
        rx = math.atan2(r[2, 1], r[2, 2])
        rz = math.atan2(r[1, 0], r[0, 0])
    return rx, ry, rz


def pose_from_xyzrpy(
    x: float, y: float, z: float, rx: float = 0.0, ry: float = 0.0, rz: float = 0.0
) -> FloatArray:
    """Pose ``T_BP`` from a position [m] and the seed's roll-pitch-yaw angles [rad].

    >>> T = pose_from_xyzrpy(0.0, 0.0, 2.0, 0.0, 0.0, math.pi / 2)
    >>> np.round(T[:3, 0], 12).tolist(), float(T[2, 3])
    ([0.0, 1.0, 0.0], 2.0)
    """
    out = np.eye(4)
    out[:3, :3] = rotation_from_rpy(rx, ry, rz)
    out[:3, 3] = (x, y, z)
    return out


def poses_from_xyzrpy(xyzrpy: ArrayLike) -> FloatArray:
    """Batch of :func:`pose_from_xyzrpy`: ``(N, 6)`` → ``(N, 4, 4)``."""
    a = np.asarray(xyzrpy, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 6:
        raise RobocraneError(f"xyzrpy batch must have shape (N, 6), got {a.shape}")
    out = np.zeros((a.shape[0], 4, 4))
    out[:, :3, :3] = rotations_from_rpy(a[:, 3:])
    out[:, :3, 3] = a[:, :3]
    out[:, 3, 3] = 1.0
    return out


def xyzrpy_from_pose(pose: ArrayLike) -> FloatArray:
    """Compact ``(x, y, z, φx, φy, φz)`` of a pose (inverse of :func:`pose_from_xyzrpy`)."""
    t = np.asarray(pose, dtype=np.float64)
    return np.array([t[0, 3], t[1, 3], t[2, 3], *rpy_from_rotation(t[:3, :3])])


def as_pose(value: ArrayLike, what: str = "pose") -> FloatArray:
    """Validate a pose given as a 4×4 matrix or as 6 numbers ``xyzrpy``."""
    a = np.asarray(value, dtype=np.float64)
    if a.shape == (6,):
        return pose_from_xyzrpy(*a.tolist())
    if a.shape != (4, 4):
        raise RobocraneError(f"{what} must be a 4x4 matrix or 6 numbers xyzrpy, got {a.shape}")
    if not math.isfinite(float(a.sum())):  # NaN and ±inf propagate through the sum
        raise RobocraneError(f"{what} contains NaN or infinity")
    return a


def skew(v: ArrayLike) -> FloatArray:
    """The cross-product matrix ``[v]`` with ``[v]·w = v × w``."""
    x, y, z = np.asarray(v, dtype=np.float64)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def exp_so3(omega: ArrayLike) -> FloatArray:
    """Rotation ``exp([ω])`` of a rotation vector ω [rad] (Rodrigues)."""
    w = np.asarray(omega, dtype=np.float64)
    theta = math.sqrt(float(w @ w))
    k = skew(w)
    if theta < 1e-8:
        return np.eye(3) + k + 0.5 * (k @ k)
    a = math.sin(theta) / theta
    b = (1.0 - math.cos(theta)) / theta**2
    return np.eye(3) + a * k + b * (k @ k)


def log_so3(rotation: ArrayLike) -> FloatArray:
    """Rotation vector ω with ``exp([ω]) = R`` [rad], ``|ω| ≤ π``."""
    r = np.asarray(rotation, dtype=np.float64)
    c = min(1.0, max(-1.0, (np.trace(r) - 1.0) / 2.0))
    theta = math.acos(c)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if theta < 1e-8:
        return 0.5 * v
    if math.pi - theta < 1e-6:
        # near π: axis from the symmetric part
        b = (r + np.eye(3)) / 2.0
        i = int(np.argmax(np.diag(b)))
        axis = b[:, i] / math.sqrt(b[i, i])
        if v @ axis < 0:
            axis = -axis
        return theta * axis
    return (theta / (2.0 * math.sin(theta))) * v


def integrate_twist(pose: ArrayLike, twist: ArrayLike, dt: float = 1.0) -> FloatArray:
    """Advance a pose by the twist ``ξ = (v, ω)`` (base coordinates) held for ``dt`` [s].

    ``p⁺ = p + v·dt`` and ``R⁺ = exp([ω]·dt)·R``: the platform origin moves with
    v and the platform turns about its own origin with ω. This is the motion
    whose first-order cable speeds are ``L̇ = −Wᵀ ξ``.
    """
    t = np.asarray(pose, dtype=np.float64)
    xi = np.asarray(twist, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = exp_so3(xi[3:] * dt) @ t[:3, :3]
    out[:3, 3] = t[:3, 3] + xi[:3] * dt
    return out


def pose_error(pose_a: ArrayLike, pose_b: ArrayLike) -> tuple[float, float]:
    """Distance between two poses: (origin distance [m], rotation angle [rad])."""
    a = np.asarray(pose_a, dtype=np.float64)
    b = np.asarray(pose_b, dtype=np.float64)
    dp = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
    dr = float(np.linalg.norm(log_so3(a[:3, :3].T @ b[:3, :3])))
    return dp, dr


def inverse_pose(pose: ArrayLike) -> FloatArray:
    """Inverse of a rigid transform."""
    t = np.asarray(pose, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = t[:3, :3].T
    out[:3, 3] = -t[:3, :3].T @ t[:3, 3]
    return out


def compose_increment(
    pose: ArrayLike,
    increment: ArrayLike,
    frame: CommandFrame = "base",
    tool: ArrayLike | None = None,
) -> FloatArray:
    """Apply an operator increment ``ΔT`` to the platform pose ``T`` (seed Appendix).

    Args:
        pose: current ``T_BP``.
        increment: ``ΔT`` as 4×4, or 6 numbers ``(ux, uy, uz, φx, φy, φz)`` [m, rad].
        frame: ``base`` (``ΔT·T``), ``platform`` (``T·ΔT``), ``tool``
            (``T·X·ΔT·X⁻¹``) or ``base-aligned`` (base-parallel axes through the
            origin of tool frame X).
        tool: ``X = T_PX``, the tool frame in platform coordinates; required for
            ``tool`` and ``base-aligned``.

    Returns:
        The new pose ``T⁺``.
    """
    t = as_pose(pose)
    dt = as_pose(increment, "increment")
    if frame == "base":
        return dt @ t
    if frame == "platform":
        return t @ dt
    if tool is None:
        raise RobocraneError(f"command frame {frame!r} needs a tool frame X")
    x = as_pose(tool, "tool frame")
    if frame == "tool":
        return t @ x @ dt @ inverse_pose(x)
    if frame == "base-aligned":
        q = (t @ x)[:3, 3]
        shift = np.eye(4)
        shift[:3, 3] = q
        unshift = np.eye(4)
        unshift[:3, 3] = -q
        return shift @ dt @ unshift @ t
    raise RobocraneError(f"unknown command frame {frame!r}; use one of {', '.join(COMMAND_FRAMES)}")
