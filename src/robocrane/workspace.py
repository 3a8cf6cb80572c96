"""Which side of the exit plane a pose is on: the crane's workspace or not.

A cable-suspended platform hangs below the plane of its exit points, right way up. The
inverse kinematics has an answer for any pose — above the plane, in it, upside down or
a kilometre away — and printing those lengths as if they meant something is how a
typo becomes a command. :func:`pose_problem` says what puts a pose outside the
workspace side, for the verbs that take a pose from the user (``robocrane ik``,
``tensions``, ``fk``'s answer, a scenario's start pose); ``--any-pose`` asks for the
answer anyway.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from robocrane.kinematics import SixLegMechanism
from robocrane.plausible import POSE, array_problem
from robocrane.poses import as_pose, xyzrpy_from_pose


def xyzrpy_problem(values: ArrayLike) -> str | None:
    """What is implausible about a compact pose ``(x, y, z, φx, φy, φz)`` (non-finite,
    a position beyond :data:`robocrane.plausible.MAX_STRUCTURE_M`, an angle beyond 2π)."""
    a = np.asarray(values, dtype=np.float64)
    if a.shape != (6,):
        return f"a pose is 6 numbers (x, y, z, rx, ry, rz), got {a.size}"
    if not np.all(np.isfinite(a)):
        return "every value must be finite"
    return array_problem(POSE, a)


def pose_problem(mech: SixLegMechanism, pose: ArrayLike) -> str | None:
    """What puts ``pose`` outside the crane's workspace side, or None.

    The workspace side: every attachment point strictly below the plane of the exit
    points (on the platform's side at home) and the platform right way up (its Z axis
    within 90° of the plane's normal towards it).
    """
    t = as_pose(pose)
    if not np.all(np.isfinite(t)):
        return "the pose is not finite"
    problem = xyzrpy_problem(xyzrpy_from_pose(t))
    if problem is not None:
        return problem
    normal, _ = mech.upper_plane()
    below = mech.plane_distances(t)
    if np.any(below <= 0.0):
        i = int(np.argmin(below))
        where = "in" if below[i] == 0.0 else f"{-below[i]:.3g} m above"
        return (f"attachment point {i + 1} is {where} the plane of the exit points; the "
                "platform hangs below it")
    if float(t[:3, 2] @ normal) <= 0.0:
        return "the platform is upside down (its Z axis points away from the exit plane)"
    return None


__all__ = ["pose_problem", "xyzrpy_problem"]
