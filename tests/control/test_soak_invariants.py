"""The soak's ground-truth distance invariant (:func:`robocrane.apps.soak.true_pose_violations`)
on constructed true-pose histories: it names a body that came inside the clearance the
controller keeps, an attachment point too near the upper plane, and lets force mode's
smaller clearance stand while the platform backs off after it."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import robocrane
from robocrane.apps import soak
from robocrane.control.settings import ControllerSettings


def _history(crane: robocrane.Crane, heights: list[float], modes: list[str],
             x: float, y: float, hold: int = soak.CLEARANCE_EVERY) -> SimpleNamespace:
    """The platform level at (x, y) at each height in each mode for ``hold`` cycles
    (1 ms apart)."""
    z = np.repeat(np.asarray(heights, dtype=float), hold)
    pose = np.repeat(crane.home[None], len(z), axis=0)
    pose[:, 0, 3], pose[:, 1, 3], pose[:, 2, 3] = x, y, z
    return SimpleNamespace(t=np.arange(len(z)) * 1e-3, pose=pose,
                           mode=np.repeat(np.array(modes), hold))


def _height_at(crane: robocrane.Crane, x: float, y: float, gap_m: float) -> float:
    """The platform's height at (x, y) whose closest body is ``gap_m`` from an obstacle."""
    from robocrane.control.clearance import ClearanceModel

    model = ClearanceModel(crane)
    grad, dist = np.zeros((1, 6)), np.zeros(1)
    pose = crane.home.copy()
    pose[0, 3], pose[1, 3] = x, y
    lo, hi = float(crane.home[2, 3]), float(crane.home[2, 3]) + 1.5  # (down is +Z)
    for _ in range(60):
        pose[2, 3] = mid = (lo + hi) / 2
        far = not model.close_pairs(pose, grad, dist) or dist[0] > gap_m
        lo, hi = (mid, hi) if far else (lo, mid)
    return lo


@pytest.fixture(scope="module")
def mobile() -> robocrane.Crane:
    return robocrane.load_crane("nist-mobile")


def test_a_body_inside_the_clearance_is_named(mobile: robocrane.Crane) -> None:
    x, y = 0.2, 0.1  # above the crate
    s = ControllerSettings()
    ok = _height_at(mobile, x, y, s.clearance_m - 0.5 * soak.TRUE_POSE_TOL_M)
    bad = _height_at(mobile, x, y, s.clearance_m - 2.0 * soak.TRUE_POSE_TOL_M)
    plane, clear, v = soak.true_pose_violations(
        mobile, _history(mobile, [mobile.home[2, 3], ok], ["rate"] * 2, x, y))
    assert not v and clear == pytest.approx(-0.5 * soak.TRUE_POSE_TOL_M, abs=1e-6)
    plane, clear, v = soak.true_pose_violations(
        mobile, _history(mobile, [ok] * 5 + [bad] * 5, ["rate"] * 10, x, y))
    assert clear == pytest.approx(-2.0 * soak.TRUE_POSE_TOL_M, abs=1e-6)
    assert len(v) == 1 and "crate" in v[0] and "at 0.025 s (rate" in v[0], v
    assert plane > 0.0


def test_force_modes_clearance_stands_while_the_platform_backs_off(
        mobile: robocrane.Crane) -> None:
    x, y = 0.2, 0.1
    touching = _height_at(mobile, x, y, 0.0)  # within force mode's clearance, not rate's
    n_back = int(soak.FORCE_RECOVERY_S * 1000)
    modes = ["force"] * 5 + ["rate"] * (n_back + 10)
    h = _history(mobile, [touching] * len(modes), modes, x, y, hold=1)
    _plane, _clear, v = soak.true_pose_violations(mobile, h)
    # the first look more than the recovery time after the last force cycle (4 ms)
    k = next(k for k in range(0, len(modes), soak.CLEARANCE_EVERY)
             if k * 1e-3 - 4e-3 > soak.FORCE_RECOVERY_S)
    assert len(v) == 1 and f"at {k * 1e-3:.3f} s (rate; the controller keeps 50 mm)" in v[0], v
    h.mode[:] = "force"
    assert soak.true_pose_violations(mobile, h)[2] == []


def test_an_attachment_point_near_the_upper_plane_is_named(mobile: robocrane.Crane) -> None:
    n, d = mobile.upper_plane()
    lowest = float((mobile.attachment_points(mobile.home) @ n - d).min())
    margin = lowest - mobile.safety.min_plane_distance_m
    up = margin + 2.0 * soak.TRUE_POSE_TOL_M  # raised this far: 2 tolerances too near
    heights = [float(mobile.home[2, 3]), float(mobile.home[2, 3]) - up]
    plane, _clear, v = soak.true_pose_violations(
        mobile, _history(mobile, heights, ["rate", "home"], 0.0, 0.0))
    assert plane == pytest.approx(-2.0 * soak.TRUE_POSE_TOL_M, abs=1e-6)
    assert len(v) == 1 and "below the upper plane at 0.005 s (home)" in v[0], v
