"""What a pose would violate, named: the panel's preview and the channel's go-to check.

:func:`check_pose` gathers, for one pose, every reason the platform must not be
commanded there — each cable below ``t_min`` or above ``t_max`` (with the payload the
controller carries), each attachment point too close to the upper plane, a singular
structure matrix, and each body–obstacle pair closer than the clearance the QP keeps
(or inside the obstacle) — plus the tensions and margins to colour the cables by.
:func:`check_path` samples the straight move from one pose to another and names the
first place it would run into a limit (the QP would stop the move there).

These are the controller's own checks (``Controller.unreachable`` is the tension, band
and plane part: the same :func:`~robocrane.control.cycle.band_problems`) with the
obstacle clearance added, which the controller leaves to its QP.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robocrane.control.cycle import band_problems, carried_band
from robocrane.poses import exp_so3, integrate_twist, log_so3, pose_from_xyzrpy

FloatArray = NDArray[np.float64]

CLEARANCE_ROWS = 24
"""Close pairs looked at per pose."""
PATH_SAMPLES = 24
"""Poses checked along a previewed move."""


@dataclass
class PoseCheck:
    """What :func:`check_pose` found.

    Attributes:
        pose: the pose checked (4×4).
        problems: every violation, named ("cable 3 below t_min by 12.0 N").
        tensions, margins: per cable [N] (NaN when W is singular).
        clearances: ``(pair name, distance [m])`` of the close pairs.
    """

    pose: FloatArray
    problems: list[str] = field(default_factory=list)
    tensions: FloatArray = field(default_factory=lambda: np.full(6, np.nan))
    margins: FloatArray = field(default_factory=lambda: np.full(6, np.nan))
    clearances: list[tuple[str, float]] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "problems": list(self.problems),
                "tensions_n": [float(t) for t in self.tensions],
                "clearances": [[n, float(d)] for n, d in self.clearances]}


def check_pose(crane: Any, pose: FloatArray, payload_mass: float,
               payload_com: Sequence[float] | FloatArray, clearance: Any = None,
               clearance_m: float = 0.0) -> PoseCheck:
    """Every reason not to command ``pose`` (see the module docstring).

    Args:
        crane: the model.
        pose: the pose (4×4).
        payload_mass, payload_com: what the platform carries [kg, m in {P}].
        clearance: a :class:`~robocrane.control.clearance.ClearanceModel` (None: no
            obstacle check).
        clearance_m: the clearance the QP keeps [m].
    """
    pose = np.asarray(pose, dtype=np.float64)
    out = PoseCheck(pose=pose)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        out.problems.append("the pose is not a finite 4×4 transform")
        return out
    rep = crane.feasibility(pose, payload_mass, np.asarray(payload_com, dtype=np.float64))
    out.tensions = np.asarray(rep.tensions, dtype=np.float64)
    out.margins = np.asarray(rep.margins, dtype=np.float64)
    out.problems.extend(rep.problems())
    if not out.problems:  # within the limits: within the band the controller keeps?
        lo, hi = carried_band(crane, pose, payload_mass, payload_com)
        out.problems.extend(band_problems(out.tensions, lo, hi))
    if clearance is not None and getattr(clearance, "obstacles", None):
        grad = np.zeros((CLEARANCE_ROWS, 6))
        dist = np.zeros(CLEARANCE_ROWS)
        names: list[str] = []
        k = clearance.close_pairs(pose, grad, dist, names)
        for name, d in zip(names[:k], dist[:k], strict=True):
            out.clearances.append((name, float(d)))
            if d < 0.0:
                out.problems.append(f"{name}: inside the obstacle by {-d:.3f} m")
            elif d < clearance_m:
                out.problems.append(f"{name}: {d:.3f} m apart, less than the clearance "
                                    f"{clearance_m:.3f} m")
    return out


def interpolate(pose_a: FloatArray, pose_b: FloatArray, s: float) -> FloatArray:
    """The pose a fraction ``s`` of the straight move from ``pose_a`` to ``pose_b``
    (the origin along the segment, the rotation along the geodesic)."""
    out = np.eye(4)
    out[:3, 3] = (1.0 - s) * pose_a[:3, 3] + s * pose_b[:3, 3]
    w = log_so3(pose_a[:3, :3].T @ pose_b[:3, :3])
    out[:3, :3] = pose_a[:3, :3] @ exp_so3(s * w)
    return out


def check_path(crane: Any, start: FloatArray, goal: FloatArray, payload_mass: float,
               payload_com: Sequence[float] | FloatArray, clearance: Any = None,
               clearance_m: float = 0.0, samples: int = PATH_SAMPLES) -> list[str]:
    """The first limit the straight move from ``start`` to ``goal`` would run into, named
    with where (empty when the way is clear; the goal itself is :func:`check_pose`'s)."""
    for i in range(1, samples):
        s = i / samples
        c = check_pose(crane, interpolate(start, goal, s), payload_mass, payload_com,
                       clearance, clearance_m)
        if c.problems:
            p = c.pose[:3, 3]
            return [f"on the way, {s:.0%} along (at {p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f} m): "
                    f"{problem}" for problem in c.problems]
    return []


def extrapolate(pose: FloatArray, twist: FloatArray, horizon_s: float = 1.0) -> FloatArray:
    """Where the platform would be after ``horizon_s`` at its commanded twist."""
    return integrate_twist(pose, twist, horizon_s)


def parse_target(text: str) -> tuple[FloatArray | None, str]:
    """A target typed as ``X, Y, Z, RX, RY, RZ`` (metres, degrees; commas or spaces)
    → ``(xyzrpy with the angles in radians, "")``, or ``(None, what is wrong)``."""
    parts = [p for p in text.replace(",", " ").replace(";", " ").split() if p]
    if len(parts) not in (3, 6):
        return None, (f"type 3 or 6 numbers: X Y Z [m] and optionally RX RY RZ [deg], "
                      f"got {len(parts)}")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        bad = next(p for p in parts if not _is_number(p))
        return None, f"{bad!r} is not a number (X Y Z [m], RX RY RZ [deg])"
    if not all(math.isfinite(v) for v in vals):
        return None, "every value must be finite"
    if len(vals) == 3:
        vals += [0.0, 0.0, 0.0]
    if any(abs(v) > 180.0 for v in vals[3:]):
        return None, "angles are in degrees, within ±180"
    out = np.array(vals[:3] + [math.radians(v) for v in vals[3:]])
    return out, ""


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def goto_command(xyzrpy: Sequence[float]) -> str:
    """The controller's go-to command for a target (radians)."""
    return "goto:" + ",".join(f"{float(v):.6f}" for v in xyzrpy)


def target_pose(xyzrpy: Sequence[float]) -> FloatArray:
    return pose_from_xyzrpy(*(float(v) for v in xyzrpy))


__all__ = ["PoseCheck", "check_path", "check_pose", "extrapolate", "goto_command",
           "interpolate", "parse_target", "target_pose"]
