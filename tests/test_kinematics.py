"""Inverse/forward kinematics and the structure matrix, against independent references."""

from __future__ import annotations

import copy
import math

import numpy as np
import pinocchio as pin
import pytest

import robocrane
from robocrane.config import read_toml
from robocrane.crane import Crane
from robocrane.errors import ForwardKinematicsError, RobocraneError
from robocrane.model import load_model_data
from robocrane.poses import integrate_twist, pose_error

from .conftest import MODELS, random_poses

S3 = math.sqrt(3.0)


def seed_eq7_lengths(a: float, b: float, h: float, pose: np.ndarray) -> np.ndarray:
    """The seed's eq. (7), written out as printed (single suspension point per vertex).

    ``pose = T·ΔT`` with ``T = trans(0, 0, h)``: the platform position is
    ``(u_x, u_y, u_z + h)`` and ``Q`` its rotation.
    """
    q = pose[:3, :3]
    ux, uy, uz = pose[0, 3], pose[1, 3], pose[2, 3] - h

    def Q(i: int, j: int) -> float:  # 1-based as in the seed
        return float(q[i - 1, j - 1])

    l1 = (-b + 2 * a * Q(1, 2) * S3 / 3 - ux, -b * S3 / 3 + 2 * a * Q(2, 2) * S3 / 3 - uy,
          -h + 2 * a * Q(3, 2) * S3 / 3 - uz)
    l2 = (b + 2 * a * Q(1, 2) * S3 / 3 - ux, -b * S3 / 3 + 2 * a * Q(2, 2) * S3 / 3 - uy,
          -h + 2 * a * Q(3, 2) * S3 / 3 - uz)
    l3 = (b - a * Q(1, 1) - a * Q(1, 2) * S3 / 3 - ux,
          -b * S3 / 3 - a * Q(2, 1) - a * Q(2, 2) * S3 / 3 - uy,
          -h - a * Q(3, 1) - a * Q(3, 2) * S3 / 3 - uz)
    l4 = (-a * Q(1, 1) - a * Q(1, 2) * S3 / 3 - ux,
          2 * b * S3 / 3 - a * Q(2, 1) - a * Q(2, 2) * S3 / 3 - uy,
          -h - a * Q(3, 1) - a * Q(3, 2) * S3 / 3 - uz)
    l5 = (a * Q(1, 1) - a * Q(1, 2) * S3 / 3 - ux,
          2 * b * S3 / 3 + a * Q(2, 1) - a * Q(2, 2) * S3 / 3 - uy,
          -h + a * Q(3, 1) - a * Q(3, 2) * S3 / 3 - uz)
    l6 = (-b + a * Q(1, 1) - a * Q(1, 2) * S3 / 3 - ux,
          -b * S3 / 3 + a * Q(2, 1) - a * Q(2, 2) * S3 / 3 - uy,
          -h + a * Q(3, 1) - a * Q(3, 2) * S3 / 3 - uz)
    return np.array([np.linalg.norm(v) for v in (l1, l2, l3, l4, l5, l6)])


@pytest.fixture(scope="module")
def single_point_crane() -> Crane:
    data = copy.deepcopy(read_toml(MODELS / "nist-large.toml"))
    data["geometry"]["exit_offset_m"] = 0.0
    crane = load_model_data(data, "nist-large-single-point")
    assert isinstance(crane, Crane)
    return crane


def test_ik_matches_seed_eq7(single_point_crane: Crane) -> None:
    c = single_point_crane
    rng = np.random.default_rng(7)
    poses = random_poses(c, rng, 300, feasible=False, spread=1.5)
    batch = c.cable_lengths(poses)
    for pose, row in zip(poses, batch, strict=True):
        want = seed_eq7_lengths(0.75, 3.0, 3.0, pose)
        np.testing.assert_allclose(c.cable_lengths(pose), want, rtol=0, atol=1e-12)
        np.testing.assert_allclose(row, want, rtol=0, atol=1e-12)


def test_ik_distinct_exit_points_against_pinocchio(crane: Crane) -> None:
    """Independent computation: pinocchio's SE3 acting on the attachment points."""
    rng = np.random.default_rng(8)
    poses = random_poses(crane, rng, 200, feasible=False, spread=1.5)
    assert len({tuple(p) for p in np.round(crane.base_points, 9)}) == 6  # distinct exit points
    batch = crane.cable_lengths(poses)
    for pose, row in zip(poses, batch, strict=True):
        m = pin.SE3(pose[:3, :3], pose[:3, 3])
        want = [np.linalg.norm(a - m.act(b)) for a, b in
                zip(crane.base_points, crane.platform_points, strict=True)]
        np.testing.assert_allclose(row, want, rtol=0, atol=1e-12)


def test_ik_batch_shapes_and_errors(large: Crane) -> None:
    assert large.cable_lengths(large.home).shape == (6,)
    assert large.cable_lengths(np.stack([large.home] * 5)).shape == (5, 6)
    assert large.cable_lengths(np.zeros((0, 4, 4))).shape == (0, 6)
    with pytest.raises(RobocraneError, match="shape"):
        large.cable_lengths(np.zeros((3, 3)))


def test_structure_matrix_is_minus_length_jacobian(crane: Crane) -> None:
    """W against central finite differences of L along the twist (on SE3): ∂L/∂ξ = −Wᵀ.

    Step 1e-6 in m/rad; central differences leave O(ε²·L''') ≈ 1e-12 plus
    rounding ≈ 1e-16·L/ε ≈ 1e-9, so compare to 1e-7.
    """
    rng = np.random.default_rng(9)
    eps = 1e-6
    for pose in random_poses(crane, rng, 50, feasible=False, spread=1.2):
        w = crane.structure_matrix(pose)
        jac = np.empty((6, 6))
        for k in range(6):
            e = np.zeros(6)
            e[k] = eps
            jac[:, k] = (crane.cable_lengths(integrate_twist(pose, e))
                         - crane.cable_lengths(integrate_twist(pose, -e))) / (2 * eps)
        np.testing.assert_allclose(jac, -w.T, atol=1e-7)
        xi = rng.normal(size=6)
        np.testing.assert_allclose(crane.cable_speeds(pose, xi), jac @ xi, atol=1e-6)
    batch = random_poses(crane, rng, 20, feasible=False)
    ws = crane.structure_matrix(batch)
    for pose, w in zip(batch, ws, strict=True):
        np.testing.assert_array_equal(w, crane.structure_matrix(pose))


def _fk_round_trip(mech: robocrane.SixLegMechanism, poses: np.ndarray, warm: bool,
                   rng: np.random.Generator) -> int:
    worst_iter = 0
    for pose in poses:
        lengths = mech.cable_lengths(pose)
        if warm:
            nudge = np.concatenate([rng.normal(size=3), rng.normal(size=3)])
            nudge *= np.array([0.01, 0.01, 0.01, math.radians(1), math.radians(1),
                               math.radians(1)]) / np.linalg.norm(nudge)
            guess = integrate_twist(pose, nudge)
        else:
            guess = None
        res = mech.forward_kinematics(lengths, guess)
        dp, dr = pose_error(res.pose, pose)
        assert dp < 1e-9 and dr < 1e-9, (dp, dr, res.iterations)
        assert res.residual <= 1e-11
        worst_iter = max(worst_iter, res.iterations)
    return worst_iter


@pytest.mark.parametrize("warm", [True, False], ids=["warm", "cold"])
def test_fk_round_trip_cranes(crane: Crane, warm: bool) -> None:
    rng = np.random.default_rng(10)
    poses = random_poses(crane, rng, 1000)
    worst = _fk_round_trip(crane, poses, warm, rng)
    if warm:
        assert worst <= 5  # Newton: 1 cm / 1° away converges in a handful of steps


@pytest.mark.parametrize("warm", [True, False], ids=["warm", "cold"])
def test_fk_round_trip_joystick(warm: bool) -> None:
    joy = robocrane.load_joystick(MODELS / "stewart-joystick.toml")
    rng = np.random.default_rng(12)
    poses = []
    while len(poses) < 1000:
        d = rng.uniform(-1, 1, 6) * np.array([0.02, 0.02, 0.02, 0.25, 0.25, 0.25])
        pose = integrate_twist(joy.home, d)
        lengths = joy.cable_lengths(pose)
        if np.all((lengths > joy.leg_min_m) & (lengths < joy.leg_max_m)):
            poses.append(pose)
    _fk_round_trip(joy, np.array(poses), warm, rng)


def test_fk_impossible_lengths_raise_with_residual(large: Crane) -> None:
    # cables 1 and 2 share platform vertex D but leave from exit points ~5.5 m apart:
    # 1 m + 1 m cannot bridge them
    lengths = np.array([1.0, 1.0, 4.0, 4.0, 4.0, 4.0])
    with pytest.raises(ForwardKinematicsError) as info:
        large.forward_kinematics(lengths)
    assert info.value.residual > 0.1
    assert "residual" in str(info.value)
    with pytest.raises(ForwardKinematicsError):
        large.forward_kinematics(np.array([4.0, 4.0, np.nan, 4.0, 4.0, 4.0]))
    with pytest.raises(ForwardKinematicsError):
        large.forward_kinematics(np.array([4.0, 4.0, -1.0, 4.0, 4.0, 4.0]))
    with pytest.raises(RobocraneError, match="shape"):
        large.forward_kinematics(np.ones(5))


def test_fk_into_is_allocation_free_form(large: Crane) -> None:
    pose = robocrane.pose_from_xyzrpy(0.2, -0.1, 3.2, 0.02, 0.01, -0.05)
    lengths = large.cable_lengths(pose)
    out = np.empty((4, 4))
    status, iters, res = large.forward_kinematics_into(lengths, np.array(large.home), out)
    assert status == 0 and res <= 1e-11 and iters >= 1
    np.testing.assert_allclose(out, pose, atol=1e-9)


def test_plane_distances(large: Crane) -> None:
    n, d = large.upper_plane()
    np.testing.assert_allclose(n, [0, 0, 1], atol=1e-12)
    assert d == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(large.plane_distances(large.home), 3.0, atol=1e-12)
