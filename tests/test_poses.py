"""Rotation convention, pose helpers and the seed's command-frame compositions."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from robocrane.errors import RobocraneError
from robocrane.poses import (
    compose_increment,
    exp_so3,
    integrate_twist,
    inverse_pose,
    log_so3,
    pose_from_xyzrpy,
    poses_from_xyzrpy,
    rotation_from_rpy,
    rpy_from_rotation,
    xyzrpy_from_pose,
)


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


@pytest.fixture
def angles() -> np.ndarray:
    return np.random.default_rng(11).uniform(-math.pi, math.pi, (200, 3))


def test_rotation_is_rz_ry_rx_and_orthonormal(angles: np.ndarray) -> None:
    for rx, ry, rz in angles:
        r = rotation_from_rpy(rx, ry, rz)
        np.testing.assert_allclose(r, _rz(rz) @ _ry(ry) @ _rx(rx), atol=1e-14)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-14)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-13)
        # pinocchio's rpy convention is the same sequence (an independent implementation)
        np.testing.assert_allclose(r, pin.rpy.rpyToMatrix(rx, ry, rz), atol=1e-14)


def test_seed_misprint_in_matrix_4_is_not_reproduced(angles: np.ndarray) -> None:
    for rx, ry, rz in angles:
        r = rotation_from_rpy(rx, ry, rz)
        correct = math.cos(rz) * math.sin(ry) * math.cos(rx) + math.sin(rz) * math.sin(rx)
        printed = math.cos(rz) * math.sin(ry) * math.cos(rx) + math.sin(rz) * math.cos(rx)
        assert r[0, 2] == pytest.approx(correct, abs=1e-14)
        if abs(math.sin(rz) * (math.sin(rx) - math.cos(rx))) > 1e-6:
            assert abs(r[0, 2] - printed) > 1e-7
    # the printed element would make the matrix non-orthogonal
    rx, ry, rz = 0.3, 0.4, 0.5
    bad = rotation_from_rpy(rx, ry, rz)
    bad[0, 2] = math.cos(rz) * math.sin(ry) * math.cos(rx) + math.sin(rz) * math.cos(rx)
    assert np.abs(bad.T @ bad - np.eye(3)).max() > 1e-3


def test_batch_equals_single_and_round_trip(angles: np.ndarray) -> None:
    rng = np.random.default_rng(3)
    xyz = rng.normal(size=(len(angles), 3))
    a = np.hstack([xyz, angles * np.array([1.0, 0.49, 1.0])])  # keep φy inside (-π/2, π/2)
    batch = poses_from_xyzrpy(a)
    for row, t in zip(a, batch, strict=True):
        np.testing.assert_allclose(t, pose_from_xyzrpy(*row), atol=1e-15)
        np.testing.assert_allclose(xyzrpy_from_pose(t), row, atol=1e-12)
    with pytest.raises(RobocraneError):
        poses_from_xyzrpy(np.zeros((3, 5)))


def test_rpy_gimbal_lock_round_trips_the_matrix() -> None:
    r = rotation_from_rpy(0.3, math.pi / 2, -0.2)
    np.testing.assert_allclose(rotation_from_rpy(*rpy_from_rotation(r)), r, atol=1e-12)


def test_exp_log_so3() -> None:
    rng = np.random.default_rng(5)
    for _ in range(200):
        w = rng.normal(size=3)
        w *= rng.uniform(0, math.pi - 1e-3) / np.linalg.norm(w)
        r = exp_so3(w)
        np.testing.assert_allclose(r, pin.exp3(w), atol=1e-13)
        np.testing.assert_allclose(log_so3(r), w, atol=1e-9)
    np.testing.assert_allclose(log_so3(exp_so3([0, 0, math.pi])), [0, 0, math.pi], atol=1e-6)


def _some_pose() -> np.ndarray:
    return pose_from_xyzrpy(0.4, -0.3, 2.8, 0.1, -0.2, 0.3)


ROTATION = np.array([0.0, 0.0, 0.0, 0.05, -0.08, 0.12])
TRANSLATION = np.array([0.1, -0.2, 0.05, 0.0, 0.0, 0.0])
TOOL = pose_from_xyzrpy(1.2, 0.0, 0.6, 0.0, math.pi / 2, 0.0)


def test_platform_frame_rotation_keeps_platform_origin() -> None:
    t = _some_pose()
    new = compose_increment(t, ROTATION, "platform")
    np.testing.assert_allclose(new[:3, 3], t[:3, 3], atol=1e-15)
    # and a translation moves along the platform's own axes
    new = compose_increment(t, TRANSLATION, "platform")
    np.testing.assert_allclose(new[:3, 3] - t[:3, 3], t[:3, :3] @ TRANSLATION[:3], atol=1e-15)
    np.testing.assert_allclose(new[:3, :3], t[:3, :3], atol=1e-15)


def test_tool_frame_rotation_keeps_tool_point() -> None:
    t = _some_pose()
    new = compose_increment(t, ROTATION, "tool", TOOL)
    np.testing.assert_allclose((new @ TOOL)[:3, 3], (t @ TOOL)[:3, 3], atol=1e-14)
    # the rotation is about the tool's own axes: R_BX⁺ = R_BX · ΔR
    np.testing.assert_allclose(
        (new @ TOOL)[:3, :3], (t @ TOOL)[:3, :3] @ rotation_from_rpy(*ROTATION[3:]), atol=1e-14
    )
    new = compose_increment(t, TRANSLATION, "tool", TOOL)
    moved = (new @ TOOL)[:3, 3] - (t @ TOOL)[:3, 3]
    np.testing.assert_allclose(moved, (t @ TOOL)[:3, :3] @ TRANSLATION[:3], atol=1e-14)


def test_base_frame_rotation_is_about_base_origin() -> None:
    t = _some_pose()
    new = compose_increment(t, ROTATION, "base")
    r = rotation_from_rpy(*ROTATION[3:])
    np.testing.assert_allclose(new[:3, 3], r @ t[:3, 3], atol=1e-14)
    np.testing.assert_allclose(new[:3, :3], r @ t[:3, :3], atol=1e-14)
    new = compose_increment(t, TRANSLATION, "base")
    np.testing.assert_allclose(new[:3, 3] - t[:3, 3], TRANSLATION[:3], atol=1e-15)


def test_base_aligned_rotation_keeps_tool_point_with_base_axes() -> None:
    t = _some_pose()
    new = compose_increment(t, ROTATION, "base-aligned", TOOL)
    np.testing.assert_allclose((new @ TOOL)[:3, 3], (t @ TOOL)[:3, 3], atol=1e-14)
    np.testing.assert_allclose(new[:3, :3], rotation_from_rpy(*ROTATION[3:]) @ t[:3, :3],
                               atol=1e-14)
    new = compose_increment(t, TRANSLATION, "base-aligned", TOOL)
    np.testing.assert_allclose((new @ TOOL)[:3, 3] - (t @ TOOL)[:3, 3], TRANSLATION[:3],
                               atol=1e-14)


def test_compositions_give_rigid_transforms_and_errors() -> None:
    t = _some_pose()
    for frame in ("base", "platform", "tool", "base-aligned"):
        new = compose_increment(t, ROTATION + TRANSLATION, frame, TOOL)  # type: ignore[arg-type]
        np.testing.assert_allclose(new[:3, :3].T @ new[:3, :3], np.eye(3), atol=1e-14)
        np.testing.assert_allclose(new[3], [0, 0, 0, 1])
    with pytest.raises(RobocraneError, match="tool frame"):
        compose_increment(t, ROTATION, "tool")
    with pytest.raises(RobocraneError, match="unknown command frame"):
        compose_increment(t, ROTATION, "sideways", TOOL)  # type: ignore[arg-type]
    with pytest.raises(RobocraneError, match="NaN"):
        compose_increment(np.full((4, 4), np.nan), ROTATION)


def test_integrate_twist_moves_origin_and_turns_about_it() -> None:
    t = _some_pose()
    xi = np.array([0.1, 0.2, -0.1, 0.3, -0.2, 0.1])
    new = integrate_twist(t, xi, 0.5)
    np.testing.assert_allclose(new[:3, 3], t[:3, 3] + 0.5 * xi[:3])
    np.testing.assert_allclose(new[:3, :3], pin.exp3(0.5 * xi[3:]) @ t[:3, :3], atol=1e-14)
    np.testing.assert_allclose(inverse_pose(new) @ new, np.eye(4), atol=1e-14)
